"""``tube-modal play``: a bag published back (the bag_player node)."""

from __future__ import annotations

import argparse

from .common import node_with
from .verb import VerbExtension


class PlayVerb(VerbExtension):
    """publish a bag back (bag_player)"""

    name = "play"
    help = "publish a bag back (bag_player)"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("bag", help="bag folder")
        parser.add_argument("--mode", choices=["timed", "respond"], default="timed")
        parser.add_argument("--rate", type=float, default=1.0, help="pace factor (0: fastest)")
        parser.add_argument("--start", type=float, default=0.0, help="start, s into the bag")
        parser.add_argument("--end", type=float, default=0.0, help="end, s into the bag (0: all)")
        parser.add_argument("--remap", nargs="+", help="rules from:=to")
        parser.add_argument("--namespace", default="tube")
        parser.add_argument("--domain-id", type=int)

    def main(self, *, args: argparse.Namespace) -> int:
        return _play(args)


def _play(args: argparse.Namespace) -> int:
    parameters = {
        "play.bag": str(args.bag),
        "play.mode": args.mode,
        "play.rate": str(float(args.rate)),
        "play.start_s": str(float(args.start)),
        "play.end_s": str(float(args.end)),
    }
    if args.remap:
        parameters["play.remap"] = f"[{','.join(args.remap)}]"
    return node_with("bag_player", args, parameters)
