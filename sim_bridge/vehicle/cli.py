"""`usv-sim serve` arguments (the MAVLink vehicle); implemented in sim_bridge.vehicle."""

from __future__ import annotations

from typing import Any


def add_serve_parser(sub: Any) -> None:
    p = sub.add_parser("serve", help="run the simulated boat as a MAVLink vehicle over UDP")
    p.set_defaults(func=_not_yet)


def _not_yet(args: Any) -> int:
    from usv_companion.cli_util import UsageError

    raise UsageError("serve is not implemented yet")
