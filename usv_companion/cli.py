"""`usv-companion`: the onboard service (and `--sitl`, `upload`)."""

from __future__ import annotations

import sys

from usv_companion.cli_util import run_main

PROG = "usv-companion"


def main(argv: list[str] | None = None) -> int:
    def body() -> int:
        sys.stderr.write(f"{PROG}: the service is not implemented yet\n")
        return 1

    return run_main(PROG, body)
