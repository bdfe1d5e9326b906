"""Run under torchrun: a short DDP training; each rank saves its final weights as rank<r>.pt."""
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from siamtpn_core.training.datasets import Procedural  # noqa: E402
from siamtpn_core.training.trainer import Trainer  # noqa: E402
from test_training import TINY, _settings  # noqa: E402


def main() -> None:
    out = Path(sys.argv[1])
    trainer = Trainer(TINY, _settings(out, epochs=1, pairs_per_epoch=32), [Procedural(seed=7)], [1.0])
    if trainer.is_main:
        torch.save(trainer.model.state_dict(), out / 'initial.pt')
    trainer.train()
    torch.save(trainer.model.state_dict(), out / f'rank{trainer.context["rank"]}.pt')
    torch.distributed.destroy_process_group()


if __name__ == '__main__':
    main()
