"""What every node and tool shares: start-up and shutdown, on-demand client nodes, launching, messages."""
