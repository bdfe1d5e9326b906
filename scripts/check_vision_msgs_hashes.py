"""Compare the RIHS01 type hashes of the built vision_msgs with those of ROS 2 Jazzy's vision_msgs 4.1.1."""
import importlib
import json
import pathlib
import sys

EXPECTED = pathlib.Path(__file__).resolve().parent.parent / 'msg' / 'vision_msgs' / 'type_hashes.json'


def built_hashes() -> dict:
    """Type hash of every message the installed vision_msgs defines, read from its type descriptions."""
    share = pathlib.Path(importlib.import_module('vision_msgs').__file__).parents[4] / 'share'
    hashes = {}
    for path in sorted((share / 'vision_msgs' / 'msg').glob('*.json')):
        data = json.loads(path.read_text())
        for entry in data['type_hashes']:
            if entry['type_name'] == f'vision_msgs/msg/{path.stem}':
                hashes[entry['type_name']] = entry['hash_string']
    return hashes


def main() -> int:
    """Exit non-zero and list the differences when a hash differs or a message is missing."""
    expected = json.loads(EXPECTED.read_text())['hashes']
    actual = built_hashes()
    bad = [f'{name}: expected {want}, built {actual.get(name, "nothing")}'
           for name, want in sorted(expected.items()) if actual.get(name) != want]
    if bad:
        print('vision_msgs type hashes differ from Jazzy\'s vision_msgs 4.1.1:', *bad, sep='\n  ')
        return 1
    print(f'vision_msgs: all {len(expected)} type hashes match Jazzy\'s vision_msgs 4.1.1')
    return 0


if __name__ == '__main__':
    sys.exit(main())
