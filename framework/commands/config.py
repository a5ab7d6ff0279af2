"""``depal config check`` validates a config with its ``extends`` chain; ``depal config diff``
shows what one config changes against another."""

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
    d = csub.add_parser("diff", help="print what config B changes against config A",
                        description="Compare two configs after resolving their extends chains: "
                                    "added (+), removed (-) and changed (~) settings by dotted path.")
    d.add_argument("base", help="config A (e.g. configs/default.yaml)")
    d.add_argument("other", help="config B (e.g. a site file extending A)")
    d.set_defaults(func=diff)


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


def diff(args: argparse.Namespace) -> int:
    from framework.config import diff_configs, load_config

    base, other = load_config(args.base), load_config(args.other)
    rows = diff_configs(base, other)
    if not rows:
        print(f"no differences between {args.base} and {args.other}")
        return 0
    print(f"{args.other} against {args.base}:")
    for op, key, old, new in rows:
        if op == "~":
            print(f"  ~ {key}: {old!r} -> {new!r}")
        elif op == "+":
            print(f"  + {key}: {new!r}")
        else:
            print(f"  - {key}: {old!r}")
    return 0
