"""``quadid fit``: fit rotor maps and piecewise-affine models (one sub-subcommand each)."""

from __future__ import annotations

import argparse

from . import fit_pwa, fit_rotor


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``fit`` subcommand with its ``rotor`` and ``pwa`` subcommands."""
    p = subparsers.add_parser(
        "fit",
        help="fit models from data: rotor maps, piecewise-affine rate models",
        description="Fit a model from thrust-stand tables or flight logs and save it as versioned JSON.",
    )
    models = p.add_subparsers(dest="model", metavar="MODEL", required=True)
    fit_rotor.register(models)
    fit_pwa.register(models)
