"""``python -m core features``: print the default feature set as features.json (FORMATS.md)."""
import sys

NAME = "features"
HELP = "print the default feature set (features.json, about 100 named features) as JSON"


def add_arguments(parser):
    parser.add_argument("--names", action="store_true",
                        help="print only the feature names, one a line, in placement order")


def run(args):
    from ..generic_head import FEATURES_JSON, default_features

    if args.names:
        for feature in default_features():
            print(feature["name"])
        return 0
    # The stored file is already the canonical text; validate it, then print it as is.
    default_features()
    sys.stdout.write(FEATURES_JSON.read_text(encoding="utf-8"))
    return 0
