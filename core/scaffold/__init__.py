"""``rodforesight plugin new``: write a pip-installable plugin distribution that passes its own tests.

:func:`write_plugin` fills the templates of one kind (:mod:`.templates`) with the plugin's names and
writes them: ``pyproject.toml`` with the entry point, the cheap plugin module, the options, a minimal
working implementation on :mod:`rodforesight.sdk`, tests calling :mod:`rodforesight.testing`, a README.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from rodforesight.core.errors import UserError
from rodforesight.core.hookspecs import API_VERSION

from .templates import KINDS

NAME = re.compile(r"^[a-z][a-z0-9]*(-[a-z0-9]+)*$")


@dataclass(frozen=True)
class PluginNames:
    """The names a plugin called ``name`` gets: registered name, distribution, import package, class prefix."""

    name: str
    distribution: str
    package: str
    prefix: str

    @classmethod
    def of(cls, name: str) -> PluginNames:
        """The names of plugin ``name`` (lower case, digits, single hyphens: ``my-model``)."""
        if not NAME.match(name):
            raise UserError(f"plugin name {name!r} must be lower-case words of letters and digits joined by single "
                             "hyphens, starting with a letter, e.g. 'my-model'")
        dist = name if name.startswith("rodforesight-") else f"rodforesight-{name}"
        prefix = "".join(part.capitalize() for part in name.split("-"))
        return cls(name, dist, dist.replace("-", "_"), prefix)


def render(text: str, names: PluginNames) -> str:
    """A template with its ``{{name}}``, ``{{dist}}``, ``{{package}}``, ``{{Prefix}}`` and ``{{api}}`` filled in."""
    for key, value in (("name", names.name), ("dist", names.distribution), ("package", names.package),
                       ("Prefix", names.prefix), ("api", API_VERSION)):
        text = text.replace("{{" + key + "}}", value)
    return text


def write_plugin(kind: str, name: str, out: str | Path = ".") -> Path:
    """Write the distribution of a ``kind`` plugin called ``name`` into ``out/<distribution>``; its folder.

    The folder must not exist yet (nothing is overwritten)."""
    if kind not in KINDS:
        raise UserError(f"plugin kind {kind!r} is unknown; allowed: {', '.join(KINDS)}")
    names = PluginNames.of(name)
    root = Path(out) / names.distribution
    if root.exists():
        raise UserError(f"{str(root)!r} exists already; choose another folder or name")
    for rel, text in KINDS[kind].items():
        path = root / render(rel, names)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(render(text, names))
    return root
