"""Base classes of network-backed decision makers: :class:`LearnedWorldModel` and :class:`LearnedPolicy`.

A subclass names its network class and config class; the base does the rest: weights from the
``checkpoint`` option (safetensors + JSON manifest, checked against the config), else the shipped
``weights/compact.safetensors`` beside the module that defines the subclass (also the ``shipped`` weights
key resumable runs digest), else an untrained network of a profile (with config overrides) and a warning;
device and threads; frames to tensors; the training hook ``build_trainable`` the ``rodforesight train`` commands call.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from rodforesight.core.errors import UserError
from rodforesight.core.policy import Frame
from rodforesight.core.task import Stage2Spec, TaskSpec, one_stage

from .config import NetworkConfig, encoder_settings
from .encoder import policy_encoder
from .frames import observation_frames


def shipped_weights(cls: type) -> Path:
    """``weights/compact.safetensors`` beside the module that defines ``cls`` (it may not exist)."""
    return Path(sys.modules[cls.__module__].__file__).parent / "weights" / "compact.safetensors"


def use_device(device: str = "cpu", threads: int | None = None) -> torch.device:
    """The torch device, after setting torch's intra-op threads when ``threads`` is given (0: torch's default)."""
    if threads:
        torch.set_num_threads(int(threads))
    return torch.device(device)


class Learned:
    """What a learned policy and a learned world model share: weights, device, frames, training hook.

    Subclasses set ``network`` (an ``nn.Module`` class built from a config), ``config_class`` (a
    :class:`~rodforesight.sdk.NetworkConfig` subclass), ``label`` (how messages name it) and ``train_hint``
    (the command that trains it).
    """

    privileged = False
    network: ClassVar[type[torch.nn.Module]]
    config_class: ClassVar[type[NetworkConfig]]
    label: ClassVar[str] = "network"
    train_hint: ClassVar[str] = "rodforesight train"
    #: the default weights; set per subclass to the module's ``weights/compact.safetensors`` unless given
    shipped: ClassVar[Path]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "shipped" not in cls.__dict__:
            cls.shipped = shipped_weights(cls)

    def __init__(self, *, checkpoint: str | None = None, profile: str = "compact", device: str = "cpu",
                 threads: int | None = None, seed: int = 0, **config: Any) -> None:
        self.device = use_device(device, threads)
        shipped = type(self).shipped
        path = Path(checkpoint) if checkpoint else (shipped if shipped.exists() and not config else None)
        if path is not None:
            net, self.manifest = self.load(path, device)
        else:
            warnings.warn(f"{type(self).__name__} has no checkpoint: its outputs come from an untrained {profile!r} "
                          f"network; pass checkpoint=PATH (see `{self.train_hint}`)", stacklevel=3)
            torch.manual_seed(seed)
            net = self.network(self.make_config(profile, **config)).to(self.device).eval()
            self.manifest = {"untrained": True, "profile": profile}
        self._adopt(net)

    def _adopt(self, net: torch.nn.Module) -> None:
        self.net = net.eval()
        self.config = net.config
        self.encoder_config = self.frame_settings(net.config)

    @classmethod
    def make_config(cls, profile: str = "compact", **overrides: Any) -> NetworkConfig:
        """The network config of a profile with field ``overrides`` (unknown ones are an error); a subclass may
        fix fields of its own (e.g. a one-stage action box)."""
        return cls.config_class.from_profile(profile, **overrides)

    @classmethod
    def frame_settings(cls, config: Any) -> Any:
        """The settings frames are prepared with (image size, history): the config's mask encoder's."""
        return encoder_settings(config.encoder)

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> tuple[torch.nn.Module, dict[str, Any]]:
        """The network and manifest of a checkpoint (built from the manifest's config, then checked).

        A missing or corrupt file, a manifest holding another kind's config, or weights that do not fit
        are a ``CheckpointError``."""
        from rodforesight.core.learning.checkpoint import CheckpointError, load_checkpoint, read_manifest

        manifest = read_manifest(path)
        try:
            net = cls.network(cls.config_class.from_dict(manifest["config"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {str(path)!r} does not hold a {cls.label} config: {exc}") from None
        load_checkpoint(path, net)
        return net.to(torch.device(device)).eval(), manifest

    @classmethod
    def from_net(cls, net: torch.nn.Module, **_: Any) -> Learned:
        """The component around an in-memory network (tests, diagnostics right after training)."""
        self = cls.__new__(cls)
        self.device, self.manifest = next(net.parameters()).device, {"in_memory": True}
        self._adopt(net)
        return self

    def frames(self, history: Sequence[Frame]) -> torch.Tensor:
        """The history's label frames as the network's input ``uint8 [T, V, S, S]`` on its device."""
        return torch.from_numpy(observation_frames(history, self.encoder_config)).to(self.device)

    def reset(self, context: dict[str, Any]) -> None:
        """Nothing episode-specific by default: the output depends on the frames alone."""


class LearnedWorldModel(Learned):
    """A :class:`~rodforesight.core.policy.WorldModel` over a :class:`~rodforesight.sdk.WorldModelNet`.

    Reads only ``frame.observation`` label images, never ``frame.info``; predicts ``[k, H + 1, 5]`` for the
    ``k`` candidate chunks in one call (one encoder pass, the chunks batched).
    """

    label = "world-model"
    train_hint = "rodforesight train world-model"

    @classmethod
    def build_trainable(cls, profile: str = "compact", policy_checkpoint: str | None = None,
                        **overrides: Any) -> torch.nn.Module:
        """The untrained network of a profile; with ``policy_checkpoint`` its encoder starts as the frozen
        policy's (architecture and weights). ``overrides`` are config fields; unknown ones are an error."""
        from rodforesight.core.learning.checkpoint import CheckpointError

        cfg = cls.make_config(profile, **overrides)
        state = None
        if policy_checkpoint is not None:
            encoder, state = policy_encoder(policy_checkpoint)
            cfg = cfg.with_encoder(encoder)
        torch.manual_seed(cfg.seed)
        net = cls.network(cfg)
        if state is not None:
            try:
                net.load_encoder_from(state)
            except RuntimeError as exc:
                raise CheckpointError(f"the encoder of {str(policy_checkpoint)!r} does not fit: {exc}") from None
        return net

    def chunk_tensor(self, chunks: np.ndarray) -> torch.Tensor:
        """Candidate chunks as the network's input ``[1, k, H, 6]`` on its device; a shape that is not
        ``[k, H, action_dim]`` is a ``UserError``."""
        chunks = np.asarray(chunks, dtype=np.float32)
        if chunks.ndim != 3 or chunks.shape[1] != self.config.horizon or chunks.shape[2] != self.config.action_dim:
            raise UserError(f"chunks of shape {chunks.shape} do not fit the world model's "
                            f"[k, {self.config.horizon}, {self.config.action_dim}]")
        return torch.from_numpy(chunks).to(self.device)[None]

    @torch.inference_mode()
    def predict(self, history: Sequence[Frame], chunks: np.ndarray) -> np.ndarray:
        """Geometry ``[k, H + 1, 5]`` after every action of every chunk (index 0: the current geometry)."""
        y = self.net(self.frames(history)[None], self.chunk_tensor(chunks))
        return y[0].cpu().numpy().astype(np.float64)


class LearnedPolicy(Learned):
    """A :class:`~rodforesight.core.policy.ChunkPolicy` over a network whose action box is its config's.

    ``full_task = True`` makes it a one-stage policy (the whole task from the initial pose, under the
    one-stage task). The task's Stage 2 box and horizon must be the network's; ``reset`` picks up the
    task's and refuses one that does not fit. Subclasses implement ``propose`` (see :meth:`clip`).
    """

    label = "policy"
    train_hint = "rodforesight train policy"
    full_task = False

    def __init__(self, spec: Stage2Spec | None = None, **options: Any) -> None:
        self.spec = spec or self.default_spec()
        super().__init__(**options)
        self.check_spec()

    @classmethod
    def default_spec(cls) -> Stage2Spec:
        """The one-stage task's Stage 2 spec for a one-stage policy, else the default Stage 2 spec."""
        return one_stage() if cls.full_task else Stage2Spec()

    @classmethod
    def build_trainable(cls, profile: str = "compact", **overrides: Any) -> torch.nn.Module:
        """The untrained network of a profile: the training hook of ``rodforesight train policy``."""
        cfg = cls.make_config(profile, **overrides)
        torch.manual_seed(cfg.seed)
        return cls.network(cfg)

    @classmethod
    def from_model(cls, net: torch.nn.Module, spec: Stage2Spec | None = None) -> LearnedPolicy:
        """A policy around an in-memory network (tests, benchmarks, right after training)."""
        self = cls.from_net(net)
        self.spec = spec or cls.default_spec()
        self.check_spec()
        return self

    def check_spec(self) -> None:
        """Refuse a Stage 2 spec whose action box or horizon is not the network's."""
        box = (tuple(self.spec.bounds.low), tuple(self.spec.bounds.high))
        if box != (tuple(self.config.action_low), tuple(self.config.action_high)):
            hint = (" (a one-stage policy runs from the initial pose under the one-stage task, ONE_STAGE_TASK)"
                    if self.full_task else "")
            raise UserError(f"the {self.label} network acts in the box low={list(self.config.action_low)}, "
                             f"high={list(self.config.action_high)}; the task's Stage 2 box is low={list(box[0])}, "
                             f"high={list(box[1])}{hint}")
        if self.spec.horizon != self.config.horizon:
            raise UserError(f"the network predicts horizon={self.config.horizon}; the task asks {self.spec.horizon}")

    def reset(self, context: dict[str, Any]) -> None:
        """Pick up the task's Stage 2 spec (refused if its box or horizon is not the network's)."""
        task: TaskSpec | None = context.get("task")
        if task is not None:
            self.spec = task.stage2
            self.check_spec()

    def clip(self, chunks: np.ndarray) -> np.ndarray:
        """Chunks clipped to the task's Stage 2 box, as float64."""
        return np.clip(np.asarray(chunks, dtype=np.float64), self.spec.bounds.low_array, self.spec.bounds.high_array)
