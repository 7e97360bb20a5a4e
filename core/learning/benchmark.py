"""Learning benchmarks: wall time of one Stage 2 decision and training throughput.

Both go through the policy plugin's public surface only: the registered class's ``build_trainable(profile)``
gives the network, ``from_model(model)`` wraps it as a ``ChunkPolicy``; a decision is one
``propose(history, k, rng)`` on two frames of side + wrist label images. Weights are random (timing does not
depend on them); frames are random labels of the network's input size.
"""

from __future__ import annotations

import os
import time
from statistics import median
from typing import Any

import numpy as np
import torch

from rodforesight.core.policy import Frame


def synthetic_history(size: int, history: int = 2, seed: int = 0) -> list[Frame]:
    """``history`` frames with random 0..4 label images of ``size`` px in both views, each with a perception
    estimate near the entry (what a rollout's frames carry; a world model may start from it)."""
    rng = np.random.default_rng(seed)
    estimate = np.array([0.3, -0.2, -2.0, 0.5, -0.4])
    return [Frame({v: rng.integers(0, 5, (size, size), dtype=np.uint8) for v in ("side", "wrist")}, True,
                  estimate=estimate.copy()) for _ in range(history)]


def bench_decision(policy_cls: Any, profile: str, threads: int, repeats: int = 11, k: int = 8) -> dict[str, Any]:
    """Median wall time (ms) of one decision: encode 2 x 2 frames, ``k`` proposals x the DDIM steps."""
    torch.set_num_threads(threads)
    model = policy_cls.build_trainable(profile).eval()
    policy = policy_cls.from_model(model)
    hist = synthetic_history(model.config.image_size, model.config.history)
    rng = np.random.default_rng(0)
    for _ in range(2):  # warm-up (and the one-time trace)
        policy.propose(hist, k, rng)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        policy.propose(hist, k, rng)
        times.append(time.perf_counter() - t0)
    counts = policy.parameter_counts() if hasattr(policy, "parameter_counts") else {}
    return {"profile": profile, "threads": threads, "decision_ms": 1000 * median(times),
            "min_ms": 1000 * min(times), "parameters": counts.get("total"), "repeats": repeats,
            "proposals": k, "steps": model.config.num_inference_steps}


def bench_world_model(wm_cls: Any, profile: str, threads: int, repeats: int = 11, k: int = 8) -> dict[str, Any]:
    """Median wall time (ms) of one world-model call inside a decision: ``k`` chunks x H actions predicted
    from the 2 x 2 latest frames (encoder once, all chunks batched)."""
    torch.set_num_threads(threads)
    net = wm_cls.build_trainable(profile).eval()
    model = wm_cls.from_net(net)
    cfg = net.config
    enc = cfg.encoder if isinstance(cfg.encoder, dict) else {}
    hist = synthetic_history(int(enc.get("image_size", 64)), int(enc.get("history", 2)))
    chunks = np.random.default_rng(0).uniform(-0.2, 0.2, (k, cfg.horizon, cfg.action_dim))
    for _ in range(2):
        model.predict(hist, chunks)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.predict(hist, chunks)
        times.append(time.perf_counter() - t0)
    return {"profile": profile, "threads": threads, "predict_ms": 1000 * median(times), "min_ms": 1000 * min(times),
            "parameters": sum(p.numel() for p in net.parameters()), "chunks": k, "horizon": cfg.horizon}


def bench_training(policy_cls: Any, profile: str, threads: int, steps: int = 5, batch: int | None = None) -> dict:
    """Training throughput (samples/s, median over ``steps`` AdamW steps after one warm-up step)."""
    torch.set_num_threads(threads)
    model = policy_cls.build_trainable(profile).train()
    bs = batch or model.config.batch_size
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    gen = torch.Generator().manual_seed(0)
    data = model.example_batch(bs, generator=gen)
    times = []
    for i in range(steps + 1):
        t0 = time.perf_counter()
        loss = model.compute_loss(data, generator=gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t0)
    return {"profile": profile, "threads": threads, "batch": bs, "samples_per_s": bs / median(times)}


def cpu_model() -> str:
    """The processor's model name (machines of one kind differ in CPU: every timing names it)."""
    try:
        for line in open("/proc/cpuinfo", encoding="utf-8"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def load_average() -> float | None:
    """The 1-minute load average (context for the timings on a shared machine)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return None
