"""stub."""


def main():
    """Run."""
    print("ptz_controller_node")
