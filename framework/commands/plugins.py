"""``depal plugins``: list every registered stage plugin with its params."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plugins", help="list registered stage plugins and their params",
                       description="List every registered stage plugin: kind, name, module, distribution, "
                                   "params with defaults and descriptions.")
    p.add_argument("--kind", help="only this kind (segmenter, classifier, grouper, pose, scene_source)")
    p.set_defaults(func=main)


def describe_params(params_model: type) -> list[str]:
    """One line per params field: name, type, default, description."""
    lines = []
    for name, field in params_model.model_fields.items():
        ann = getattr(field.annotation, "__name__", str(field.annotation))
        default = field.get_default(call_default_factory=True)
        desc = (field.description or "").strip().replace("\n", " ")
        lines.append(f"      {name} ({ann}, default {default!r}): {desc}")
    return lines


def main(args: argparse.Namespace) -> int:
    from framework.plugin_manager import build_registry, get_plugin_manager

    registry = build_registry(get_plugin_manager())
    entries = [r for r in registry.all() if not args.kind or r.kind == args.kind]
    if not entries:
        print("no stage plugins registered" + (f" of kind {args.kind!r}" if args.kind else ""))
    current = None
    for reg in entries:
        if reg.kind != current:
            print(f"{reg.kind}:")
            current = reg.kind
        doc = (reg.cls.__doc__ or "").strip().splitlines()
        print(f"  {reg.name}  ({reg.module}, distribution {reg.distribution or 'unknown'})")
        if doc:
            print(f"    {doc[0]}")
        lines = describe_params(reg.cls.Params)
        if lines:
            print("    params:")
            print("\n".join(lines))
    return 0
