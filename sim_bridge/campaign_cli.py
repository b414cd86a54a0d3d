"""`usv-sim campaign` arguments (Monte Carlo runs)."""

from __future__ import annotations

from typing import Any


def add_campaign_parser(sub: Any) -> None:
    p = sub.add_parser("campaign", help="Monte Carlo runs over seeds (not implemented yet)")
    p.set_defaults(func=_not_yet)


def _not_yet(args: Any) -> int:
    from usv_companion.cli_util import UsageError

    raise UsageError("campaign is not implemented yet")
