"""Training SiamTPN: dataset readers, pair sampling, labels, losses and the (distributed) loop."""
