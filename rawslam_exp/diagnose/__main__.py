"""``python -m rawslam_exp.diagnose basin SCENE [...]``: mechanism diagnostics."""
import importlib
import sys

COMMANDS = {"basin": "rawslam_exp.diagnose.basin"}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        print(f"usage: python -m rawslam_exp.diagnose {{{','.join(COMMANDS)}}} ...", file=sys.stderr)
        return 2
    return importlib.import_module(COMMANDS[argv[0]]).main(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
