"""``python -m cobev_app``: the same as ``cobev serve``."""

from __future__ import annotations

import sys

from cobev.cli.main import main

if __name__ == "__main__":
    sys.exit(main(["serve", *sys.argv[1:]]))
