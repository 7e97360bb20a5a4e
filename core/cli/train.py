"""``rodforesight train policy``: train a registered policy's network on a demonstration store.

The policy plugin provides the network through its training hook (``build_trainable(profile)`` on the
registered class); the generic trainer in :mod:`rodforesight.core.learning` does the rest.
"""

from __future__ import annotations

import argparse
import json

from rodforesight.core.cli.arguments import positive_int
from rodforesight.core.errors import UserError
from rodforesight.core.registry import get_registry
from rodforesight.core.specs import parse_assignments


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``train`` with its ``policy`` action."""
    p = sub.add_parser("train", help="train learned components on demonstration data")
    s = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    t = s.add_parser("policy", help="train a Stage 2 policy (default: the diffusion policy)")
    t.add_argument("--data", required=True, help="a collect output folder (DIR/demos.zarr) or the zarr store")
    t.add_argument("--profile", default="compact", help="network profile: compact or paper")
    t.add_argument("--out", required=True, help="output folder (best/last/resume checkpoints, loss.png)")
    t.add_argument("--epochs", type=positive_int, help="epochs (default: the profile's)")
    t.add_argument("--resume", action="store_true", help="continue the interrupted run in --out exactly")
    t.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"), help="training device")
    t.add_argument("--limit-samples", type=positive_int, help="use only the first N samples of each split")
    t.add_argument("--threads", type=positive_int, help="torch CPU threads (default: torch's)")
    t.add_argument("--policy", default="diffusion", help="registered policy whose network to train")
    t.add_argument("--runs", type=positive_int, default=1,
                   help="independent runs (seeds seed, seed+1, ...; the paper's validation selection over three "
                        "runs): each in OUT/run-N/, the lowest validation loss copied to OUT/best.*")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field of the profile, e.g. --set lr=3e-4 (TOML or JSON values)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=run)
    w = s.add_parser("world-model", help="train a world model on matched branches (replicas, best kept)")
    w.add_argument("--branches", required=True, help="a branches output folder (DIR/branches.zarr)")
    w.add_argument("--policy", required=True, help="the frozen policy's checkpoint (its encoder starts the model's)")
    w.add_argument("--out", required=True, help="output folder: replica-N/ and best.safetensors + best.json")
    w.add_argument("--world-model", default="gru", help="registered world model whose network to train")
    w.add_argument("--profile", default="compact", help="network profile")
    w.add_argument("--epochs", type=positive_int, help="epochs (default: the model's)")
    w.add_argument("--replicas", type=positive_int, help="independent replicas (default: the model's, paper 3)")
    w.add_argument("--resume", action="store_true", help="continue interrupted replicas in --out exactly")
    w.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"), help="training device")
    w.add_argument("--limit-samples", type=positive_int, help="use only the first N panels of each split")
    w.add_argument("--threads", type=positive_int, help="torch CPU threads (default: torch's)")
    w.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set hidden=128 (TOML or JSON values)")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    w.set_defaults(func=run_world_model)


def run(args: argparse.Namespace) -> int:
    """Build the policy's trainable through the registry and train it (``--runs`` N: N seeds, best kept)."""
    cls = get_registry().load("policies", args.policy)
    if not hasattr(cls, "build_trainable"):
        raise UserError(f"policy {args.policy!r} has no training hook (build_trainable); nothing to train")
    overrides = parse_assignments(args.set, "--set")
    if args.runs < 1:
        raise UserError(f"--runs={args.runs} must be >= 1")
    if args.runs == 1:
        model = cls.build_trainable(args.profile, **overrides)
        if args.resume:
            _check_resume(args.out, model)
        summary = _train_one(model, args.data, args.out, args)
        print(json.dumps(summary, indent=1))
        return 0
    def build(**kw):
        return cls.build_trainable(args.profile, **{**overrides, **kw})

    doc = _train_runs(build, build(), args.data, args, args.runs, "run")
    print(json.dumps(doc, indent=1, default=str))
    return 0


def _check_resume(out, model) -> None:
    """Refuse, before any training, a resume state in ``out`` that ``model`` cannot continue from."""
    from rodforesight.core.learning.trainer import check_resume  # torch: only when training

    check_resume(out, model)


def _settings(args: argparse.Namespace) -> dict:
    """The trainer settings the command's options give."""
    return {"epochs": args.epochs, "device": args.device, "limit_samples": args.limit_samples,
            "threads": args.threads, "progress": not args.no_progress}


def _train_one(model, data: str, out, args: argparse.Namespace) -> dict:
    """One resumable training run of ``model`` on ``data`` into ``out`` with the command's settings."""
    from rodforesight.core.learning.trainer import train_on_store  # torch: only when training

    return train_on_store(model, data, out, resume=args.resume, **_settings(args))


def _train_runs(build, probe, data: str, args: argparse.Namespace, runs: int, prefix: str) -> dict:
    """``runs`` independent runs in ``OUT/<prefix>-N/``, the best copied to ``OUT/best.*``."""
    from rodforesight.core.learning.runs import train_runs  # torch: only when training

    return train_runs(build, probe, data, args.out, runs, prefix, resume=args.resume, **_settings(args))


def run_world_model(args: argparse.Namespace) -> int:
    """Train the replicas (independent initialisation and data order) and keep the lowest validation loss."""
    cls = get_registry().load("world_models", args.world_model)
    if not hasattr(cls, "build_trainable"):
        raise UserError(f"world model {args.world_model!r} has no training hook (build_trainable)")
    overrides = parse_assignments(args.set, "--set")

    def build(**kw):
        return cls.build_trainable(args.profile, policy_checkpoint=args.policy, **{**overrides, **kw})

    probe = build()
    replicas = args.replicas or int(getattr(probe.config, "replicas", 1))
    if replicas < 1:
        raise UserError(f"--replicas={replicas} must be >= 1")
    doc = _train_runs(build, probe, args.branches, args, replicas, "replica")
    print(json.dumps(doc, indent=1, default=str))
    return 0
