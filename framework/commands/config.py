"""``depal config check``: validate a config with its ``extends`` chain."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="check pipeline configs",
                       description="Validate pipeline configs.")
    csub = p.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    c = csub.add_parser("check", help="validate a config (with its extends chain) against the plugins",
                        description="Validate a config file, its extends chain and every stage's params.")
    c.add_argument("file", help="config YAML")
    c.add_argument("--show", action="store_true", help="print the merged config")
    c.set_defaults(func=check)


def check(args: argparse.Namespace) -> int:
    from framework.engine import Engine

    engine = Engine.from_file(args.file)
    loaded = engine.loaded
    chain = " <- ".join(loaded.files)
    routes = ", ".join(f"{k} -> {'drop' if b is None else b.grouper.name + ' -> ' + b.pose.name}"
                       for k, b in engine.graph.branches.items())
    print(f"ok: {chain}")
    print(f"  segmenter {loaded.config.segmenter.plugin}, classifier {loaded.config.classifier.plugin}; {routes}")
    if args.show:
        print(loaded.text, end="")
    return 0
