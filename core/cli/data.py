"""``rodforesight data verify DIR [--repair]``: check a data set trajectory by trajectory;
``rodforesight data merge DIR DIR... --out DIR``: one data set from several (e.g. branch rounds)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rodforesight.core.data.resume import repair_collection, store_path
from rodforesight.core.data.store import DemoStore, merge_stores
from rodforesight.core.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("data", help="demonstration data sets: verify (and repair) a collection")
    actions = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    v = actions.add_parser("verify", help="re-hash every stored trajectory; list the damaged ones")
    v.add_argument("dir", help="a collect output folder (holding demos.zarr) or the store itself")
    v.add_argument("--repair", action="store_true",
                   help="drop the damaged trajectories, so the next collect collects them again")
    v.add_argument("--json", action="store_true", help="print JSON")
    v.set_defaults(func=run_verify)
    m = actions.add_parser("merge", help="one data set holding every trajectory of several of the same kind")
    m.add_argument("dirs", nargs="+", help="collect or branches output folders (or the stores)")
    m.add_argument("--out", required=True, help="a new output folder (its store is named as the sources')")
    m.set_defaults(func=run_merge)


def run_merge(args: argparse.Namespace) -> int:
    """Merge the stores and print what the new one holds."""
    paths = [store_path(d) for d in args.dirs]
    out = Path(args.out) / paths[0].name
    if out.exists():
        raise UserError(f"--out {args.out!r} already holds {out.name}; merge into a new folder")
    with merge_stores(paths, out) as store:
        print(json.dumps({"store": str(out), "trajectories": store.n_trajectories, "samples": len(store),
                          "sources": store.meta["sources"], "content_hash": store.content_hash()}, indent=1))
    return 0


def run_verify(args: argparse.Namespace) -> int:
    """Print trajectories, samples, damaged trajectories with reasons and the content hash; exit 1 when
    damaged trajectories remain (none remain after ``--repair``)."""
    path = store_path(args.dir)
    if not (path / "zarr.json").exists():
        raise UserError(f"{str(args.dir)!r} holds no demonstration store (no demos.zarr/zarr.json)")
    with DemoStore.open(path) as store:
        damaged = store.damaged()
        report = {"store": str(path), "trajectories": store.n_trajectories, "samples": len(store),
                  "damaged": damaged}
    if damaged and args.repair:
        report["dropped"] = repair_collection(args.dir)
    with DemoStore.open(path) as store:
        remaining = store.damaged()
        report["content_hash"] = None if remaining else store.content_hash()
        report["trajectories_now"] = store.n_trajectories
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(f"{path}: {report['trajectories']} trajectories, {report['samples']} samples, "
              f"{len(damaged)} damaged")
        for key, why in damaged.items():
            print(f"  damaged {key}: {why}")
        if "dropped" in report:
            print(f"repaired: dropped {len(report['dropped'])} trajectories; the next collect collects them again")
        if report["content_hash"]:
            print(f"content hash {report['content_hash']}")
    return 1 if remaining else 0
