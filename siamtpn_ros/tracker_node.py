"""stub."""


def main():
    """Run."""
    print("tracker_node")
