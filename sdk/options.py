"""``LearnedOptions``: the options every learned component takes from a configuration (pure data, no torch)."""

from __future__ import annotations

from dataclasses import dataclass

from rodforesight.core.errors import UserError


def check_device(device: str, threads: int) -> None:
    """Refuse a torch device other than ``cpu``/``cuda``/``cuda:N`` and a negative thread count."""
    if device != "cpu" and not device.startswith("cuda"):
        raise UserError(f"device={device!r}; allowed: cpu, cuda, cuda:N")
    if threads < 0:
        raise UserError(f"threads={threads} must be >= 0")


@dataclass(frozen=True)
class LearnedOptions:
    """The keys a configuration may set under ``<slot>.options`` for a network-backed policy or world model.

    ``checkpoint``: weights written by ``rodforesight train ...`` (``.safetensors`` with its JSON manifest);
    empty: the distribution's shipped ``weights/compact.safetensors`` if present, else an untrained network
    (with a warning). ``device``: ``cpu``, ``cuda`` or ``cuda:N``. ``threads``: torch intra-op threads (0:
    torch's default). ``seed``: initialisation of an untrained network.
    """

    checkpoint: str = ""
    device: str = "cpu"
    threads: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        check_device(self.device, self.threads)
