"""The generic trainer: AdamW, EMA of weights, validation each epoch, keep the best, exact resume.

Works with any *trainable* (see :mod:`rodforesight.core.learning`). Outputs in ``out``:

* ``best.safetensors`` / ``best.json``: EMA weights of the epoch with the lowest validation loss (the
  training loss when there is no validation split), the manifest (profile, config, data hash, epoch,
  train/val loss, versions);
* ``last.safetensors`` / ``last.json``: EMA weights after the latest epoch;
* ``resume.safetensors`` / ``resume.json``: model, EMA and optimizer tensors, the noise generator's
  state, the position in the epoch's data order and the loss history; written every
  ``save_every_steps`` steps and at each epoch end, so ``resume=True`` continues exactly (same data
  order, same noise, same losses) from the last save;
* ``history.json`` and ``loss.png``: per-epoch losses, wall time and samples/s.

The data order of epoch ``e`` is ``default_rng([seed, e]).permutation(n)``, a function of the seed and
epoch alone, so a resumed run replays it without storing it. Diffusion noise and timesteps come from one
``torch.Generator`` whose state is checkpointed. Validation uses a fixed generator (the same noise every
epoch), so epochs are compared on equal terms.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rodforesight.core.errors import UserError

from ..progress import progress_bar
from .checkpoint import (
    CheckpointError,
    learning_versions,
    load_tensors,
    optimizer_state,
    optimizer_tensors,
    save_checkpoint,
    save_tensors,
)
from .datasets import DemoDataset
from .trainable import WeightedSampling, check_trainable


def check_resume(out: str | Path, model: torch.nn.Module) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The resume state in ``out`` (tensors, manifest) once it is known to be one ``model`` can continue
    from: present, intact (the weights' sha256), a resume state and not another file, of the same config.
    A :class:`CheckpointError` naming the file says what is wrong, so a command can check every run it will
    resume before training any."""
    out = Path(out)
    if not (out / "resume.json").exists():
        raise CheckpointError(f"nothing to resume in {str(out)!r} (no resume.json)")
    tensors, man = load_tensors(out / "resume")
    if man.get("kind") != "resume":
        raise CheckpointError(f"{str(out / 'resume.json')!r} is not a resume state (kind {man.get('kind')!r})")
    if man.get("config") != model.config.to_dict():
        from .checkpoint import config_mismatch

        diff = config_mismatch(model.config.to_dict(), man.get("config") or {})
        raise CheckpointError(f"cannot resume: the run in {str(out)!r} used another config: " + "; ".join(diff))
    return tensors, man


@dataclass
class TrainerConfig:
    """Optimisation and bookkeeping settings of one training run."""

    epochs: int = 80
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-6
    ema_decay: float = 0.999
    grad_clip: float = 1.0
    seed: int = 0
    device: str = "auto"
    threads: int | None = None
    save_every_steps: int = 200
    eval_train_samples: int = 1024
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "save_every_steps"):
            if getattr(self, name) < 1:
                raise UserError(f"trainer.{name}={getattr(self, name)} must be >= 1")
        if self.device not in ("auto", "cpu", "cuda") and not self.device.startswith("cuda:"):
            raise UserError(f"device={self.device!r}; allowed: auto, cpu, cuda")
        if not 0.0 <= self.ema_decay < 1.0:
            raise UserError(f"ema_decay={self.ema_decay} must lie in [0, 1)")

    def resolved_device(self) -> torch.device:
        """``auto`` -> CUDA when available, else CPU; asking for CUDA without one is an error."""
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise UserError(f"device={self.device!r} was asked for but torch sees no CUDA device "
                             f"(torch {torch.__version__}); use device cpu or auto")
        return torch.device(self.device)


class EMA:
    """Exponential moving average of parameters and float buffers, with the usual warm-up
    ``decay_k = min(decay, (1 + k) / (10 + k))``."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.decay = decay
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: torch.nn.Module, step: int) -> None:
        """Blend the model's current weights into the average."""
        d = min(self.decay, (1.0 + step) / (10.0 + step))
        for k, v in model.state_dict().items():
            s = self.shadow[k]
            if v.dtype.is_floating_point:
                s.mul_(d).add_(v.detach(), alpha=1.0 - d)
            else:
                s.copy_(v)

    @contextmanager
    def applied(self, model: torch.nn.Module):
        """Temporarily load the averaged weights into ``model``."""
        saved = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.shadow)
        try:
            yield model
        finally:
            model.load_state_dict(saved)


def epoch_order(seed: int, epoch: int, n: int, weights: np.ndarray | None = None) -> np.ndarray:
    """The data order of one epoch: a function of the seed, the epoch (and the fixed sample weights) only.

    Without weights a permutation; with weights ``n`` draws with replacement in proportion to them (a
    trainable's balanced sampling, e.g. over phases), so an epoch has the same length either way.
    """
    rng = np.random.default_rng([seed, epoch])
    if weights is None:
        return rng.permutation(n)
    w = np.asarray(weights, dtype=float)
    if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
        raise UserError(f"sample weights must be {n} finite non-negative values with a positive sum")
    return rng.choice(n, size=n, replace=True, p=w / w.sum())


class Trainer:
    """Trains one trainable on a training and an optional validation :class:`DemoDataset`."""

    def __init__(self, model: torch.nn.Module, train: DemoDataset, val: DemoDataset | None, cfg: TrainerConfig,
                 out: str | Path, *, data_hash: str = "", manifest: dict[str, Any] | None = None,
                 log: Callable[[str], None] = print) -> None:
        if len(train) < 1:
            raise UserError("the training split has no samples")
        self.cfg = cfg
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.device = cfg.resolved_device()
        self.model = model.to(self.device)
        self.train_set, self.val_set = train, (val if val is not None and len(val) else None)
        self.data_hash = data_hash
        self.extra = dict(manifest or {})
        self.log = log
        check_trainable(model)
        self.fields = tuple(model.batch_fields)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.ema = EMA(self.model, cfg.ema_decay)
        self.gen = torch.Generator(device=self.device).manual_seed(cfg.seed)
        cuda = self.device.type == "cuda"
        self.amp_dtype = (torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16) if cuda else None
        self.scaler = torch.amp.GradScaler("cuda", enabled=cuda and self.amp_dtype == torch.float16)
        self.epoch, self.pos, self.step = 0, 0, 0
        self.run_loss, self.run_n = 0.0, 0
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self.weights = None
        if isinstance(model, WeightedSampling):
            self.weights = np.asarray(model.sample_weights(train.view), dtype=float)
            self.extra["sampling"] = model.sampling

    # ------------------------------------------------------------------ one step
    def _to_device(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {k: batch[k].to(self.device, non_blocking=True) for k in self.fields}

    def _autocast(self):
        if self.amp_dtype is None:
            return nullcontext()
        return torch.autocast(device_type="cuda", dtype=self.amp_dtype)

    def train_step(self, batch: dict[str, torch.Tensor]) -> float:
        """One AdamW step on a batch; returns its loss."""
        self.model.train()
        with self._autocast():
            loss = self.model.compute_loss(self._to_device(batch), generator=self.gen)
        self.opt.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        if self.cfg.grad_clip:
            self.scaler.unscale_(self.opt)
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        self.scaler.step(self.opt)
        self.scaler.update()
        self.step += 1
        self.ema.update(self.model, self.step)
        value = float(loss.detach())
        if not math.isfinite(value):
            raise FloatingPointError(f"training loss became {value} at step {self.step}")
        return value

    @torch.no_grad()
    def evaluate(self, data: DemoDataset, limit: int | None = None) -> float:
        """Mean loss of the EMA weights on ``data`` with fixed noise (the same every call)."""
        n = len(data) if limit is None else min(limit, len(data))
        gen = torch.Generator(device=self.device).manual_seed(self.cfg.seed + 1_000_003)
        total = 0.0
        with self.ema.applied(self.model):
            self.model.eval()
            for a in range(0, n, self.cfg.batch_size):
                idx = np.arange(a, min(n, a + self.cfg.batch_size))
                with self._autocast():
                    loss = self.model.compute_loss(self._to_device(data.batch(idx)), generator=gen)
                total += float(loss) * len(idx)
        return total / n

    # ------------------------------------------------------------------ saving and resuming
    def _manifest(self, epoch: int, train_loss: float | None, val_loss: float | None) -> dict[str, Any]:
        return {"data_hash": self.data_hash, "epoch": epoch, "train_loss": train_loss, "val_loss": val_loss,
                "trainer": asdict(self.cfg), "samples": {"train": len(self.train_set),
                                                           "val": len(self.val_set) if self.val_set else 0},
                "versions": learning_versions(), **self.extra}

    def save_resume(self) -> None:
        """Write the full training state (see the module docstring)."""
        tensors = {f"model.{k}": v for k, v in self.model.state_dict().items()}
        tensors.update({f"ema.{k}": v for k, v in self.ema.shadow.items()})
        opt_t, opt_meta = optimizer_tensors(self.opt)
        tensors.update(opt_t)
        tensors["rng.noise"] = self.gen.get_state()
        state = {"epoch": self.epoch, "pos": self.pos, "step": self.step, "run_loss": self.run_loss,
                 "run_n": self.run_n, "history": self.history, "best": self.best, "optimizer": opt_meta,
                 "scaler": {k: (float(v) if isinstance(v, float) else v) for k, v in self.scaler.state_dict().items()},
                 "device": self.device.type}
        cfg = self.model.config.to_dict()
        save_tensors(self.out / "resume", tensors, {"kind": "resume", "profile": cfg.get("profile"), "config": cfg,
                                                    "data_hash": self.data_hash, "trainer": asdict(self.cfg),
                                                    "state": state})

    def load_resume(self) -> None:
        """Restore the state written by :meth:`save_resume`; refuses a run of another config or data set."""
        tensors, man = check_resume(self.out, self.model)
        if man.get("data_hash") != self.data_hash:
            raise CheckpointError(f"cannot resume: the run in {str(self.out)!r} trained on data set "
                                  f"{man.get('data_hash')!r}, this one is {self.data_hash!r}")
        st = man["state"]
        self.model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
        for k, v in tensors.items():
            if k.startswith("ema."):
                self.ema.shadow[k[4:]].copy_(v)
        self.opt.load_state_dict(optimizer_state({k: v for k, v in tensors.items() if k.startswith("optim.")},
                                                 st["optimizer"]))
        self.gen.set_state(tensors["rng.noise"])
        if st.get("scaler"):
            self.scaler.load_state_dict(st["scaler"])
        self.epoch, self.pos, self.step = st["epoch"], st["pos"], st["step"]
        self.run_loss, self.run_n = st["run_loss"], st["run_n"]
        self.history, self.best = st["history"], st["best"]

    # ------------------------------------------------------------------ the loop
    def fit(self, resume: bool = False, stop_after_steps: int | None = None) -> dict[str, Any]:
        """Train to ``cfg.epochs``; ``resume`` continues from ``out/resume``. ``stop_after_steps`` ends the
        call early after that many steps of this call (simulates an interruption; state is saved)."""
        if resume:
            self.load_resume()
            self.log(f"resuming at epoch {self.epoch + 1}, batch {self.pos}, step {self.step}")
        n, bs = len(self.train_set), self.cfg.batch_size
        batches = math.ceil(n / bs)
        done_here = 0
        while self.epoch < self.cfg.epochs:
            order = epoch_order(self.cfg.seed, self.epoch, n, self.weights)
            t0 = time.perf_counter()
            start_pos = self.pos
            bar = progress_bar(range(self.pos, batches), total=batches, initial=self.pos, enabled=self.cfg.progress,
                               desc=f"epoch {self.epoch + 1}/{self.cfg.epochs}", unit="batch", leave=False)
            for b in bar:
                idx = order[b * bs: (b + 1) * bs]
                loss = self.train_step(self.train_set.batch(idx))
                self.run_loss += loss * len(idx)
                self.run_n += len(idx)
                self.pos = b + 1
                bar.set_postfix(loss=f"{loss:.4f}", mean=f"{self.run_loss / self.run_n:.4f}")
                done_here += 1
                if stop_after_steps is not None and done_here >= stop_after_steps:
                    self.save_resume()
                    bar.close()
                    return {"stopped": True, "step": self.step, "epoch": self.epoch}
                if self.step % self.cfg.save_every_steps == 0:
                    self.save_resume()
            bar.close()
            wall = time.perf_counter() - t0
            self._end_epoch(wall, (self.pos - start_pos) * bs)
        return self.summary()

    def _end_epoch(self, wall: float, samples_timed: int) -> None:
        train_loss = self.run_loss / max(1, self.run_n)
        val_loss = self.evaluate(self.val_set) if self.val_set is not None else None
        train_eval = self.evaluate(self.train_set, self.cfg.eval_train_samples)
        rec = {"epoch": self.epoch + 1, "step": self.step, "train_loss": train_loss, "train_eval_loss": train_eval,
               "val_loss": val_loss, "wall_s": round(wall, 2),
               "samples_per_s": round(min(samples_timed, len(self.train_set)) / wall, 1) if wall > 0 else None}
        self.history.append(rec)
        score = val_loss if val_loss is not None else train_eval
        cfg_epoch = self.epoch + 1
        save_checkpoint(self.out / "last", self.model, self._manifest(cfg_epoch, train_loss, val_loss),
                        state=self.ema.shadow)
        if self.best is None or score < self.best["score"]:
            self.best = {"epoch": cfg_epoch, "score": score, "train_loss": train_loss, "val_loss": val_loss}
            save_checkpoint(self.out / "best", self.model, self._manifest(cfg_epoch, train_loss, val_loss),
                            state=self.ema.shadow)
        self.epoch += 1
        self.pos, self.run_loss, self.run_n = 0, 0.0, 0
        self.save_resume()
        (self.out / "history.json").write_text(json.dumps(self.history, indent=1) + "\n")
        plot_losses(self.history, self.out / "loss.png")
        val_txt = f", val {val_loss:.4f}" if val_loss is not None else ""
        self.log(f"epoch {cfg_epoch}/{self.cfg.epochs}: train {train_loss:.4f} (EMA {train_eval:.4f}){val_txt}, "
                 f"{rec['samples_per_s']} samples/s")

    def summary(self) -> dict[str, Any]:
        """Best epoch, last losses, throughput and where the weights are."""
        sps = [h["samples_per_s"] for h in self.history if h.get("samples_per_s")]
        return {"best": self.best, "epochs": len(self.history), "steps": self.step,
                "last": self.history[-1] if self.history else None,
                "median_samples_per_s": float(np.median(sps)) if sps else None,
                "weights": str(self.out / "best.safetensors"), "device": self.device.type}


def plot_losses(history: list[dict[str, Any]], path: Path) -> None:
    """Loss-curve PNG: training (running mean and EMA evaluation) and validation per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(ep, [h["train_loss"] for h in history], label="train (running)")
    ax.plot(ep, [h["train_eval_loss"] for h in history], label="train (EMA, fixed noise)")
    if any(h["val_loss"] is not None for h in history):
        ax.plot(ep, [h["val_loss"] for h in history], label="val (EMA, fixed noise)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("noise-prediction MSE")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def open_demo_store(data: str | Path):
    """The store at ``data``: a ``collect`` folder (``demos.zarr``), a ``branches`` folder
    (``branches.zarr``) or the zarr store itself."""
    from rodforesight.core.data.store import DemoStore

    p = Path(data)
    for name in ("demos.zarr", "branches.zarr"):
        if (p / name).exists():
            p = p / name
            break
    if not p.exists():
        raise UserError(f"data set {str(data)!r}: no data set there (expected DIR/demos.zarr or DIR/branches.zarr)")
    return DemoStore.open(p)


def train_on_store(model: torch.nn.Module, data: str | Path, out: str | Path, *, epochs: int | None = None,
                   resume: bool = False, device: str = "auto", limit_samples: int | None = None,
                   threads: int | None = None, progress: bool = True, save_every_steps: int = 200,
                   log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train a trainable on a demonstration store: the train split to learn, the val split (held-out hole
    cells) to select; optimisation settings from the model's config (``epochs``, ``batch_size``, ``lr``,
    ``weight_decay``, ``ema_decay``, ``grad_clip``, ``seed``) unless given here."""
    store = open_demo_store(data)
    data_hash = store.content_hash()
    check_trainable(model)
    fields = tuple(model.batch_fields)
    train = DemoDataset(store.view(split="train"), fields, limit=limit_samples)
    val_view = store.view(split="val")
    val = DemoDataset(val_view, fields, limit=limit_samples) if len(val_view) else None
    if val is None:
        log("note: the data set has no validation samples; the best epoch is chosen by the training loss")
    c = model.config
    cfg = TrainerConfig(epochs=epochs or c.epochs, batch_size=c.batch_size, lr=c.lr, weight_decay=c.weight_decay,
                        ema_decay=c.ema_decay, grad_clip=c.grad_clip, seed=c.seed, device=device, threads=threads,
                        progress=progress, save_every_steps=save_every_steps)
    extra = {"data": str(Path(data).resolve()), "limit_samples": limit_samples,
             "data_counts": store.counts()}
    trainer = Trainer(model, train, val, cfg, out, data_hash=data_hash, manifest=extra, log=log)
    n_params = sum(p.numel() for p in model.parameters())
    log(f"training {c.to_dict().get('profile')} ({n_params / 1e6:.2f} M parameters) on {len(train)} samples "
        f"(val {len(val) if val else 0}), {cfg.epochs} epochs, batch {cfg.batch_size}, lr {cfg.lr}, "
        f"device {trainer.device.type}, data {data_hash[:19]}…")
    summary = trainer.fit(resume=resume)
    (Path(out) / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
