"""stub."""


def main():
    """Run."""
