"""belief_node: placeholder until its issue lands (see issues)."""

import sys


def main(argv: list[str] | None = None) -> int:
    print("belief_node is not implemented yet", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
