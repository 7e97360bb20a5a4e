"""Packaging: a regular (wheel) install and the editable install both import from outside the repo."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PROBE = (
    "import rodforesight.core.cli.main, rodforesight.backends, rodforesight.perception, rodforesight.policies\n"
    "from rodforesight.core.cli.arguments import cases_dir\n"
    "assert (cases_dir() / 'in_distribution.json').is_file()\n"
    "print(rodforesight.core.cli.__file__)\n"
)


def test_wheel_contains_mapped_packages_and_data(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "-w", str(tmp_path), str(REPO)], check=True, cwd=tmp_path)
    wheel = next(tmp_path.glob("rodforesight-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for must in ("rodforesight/core/cli/main.py", "rodforesight/core/resources/default.toml",
                 "rodforesight/core/resources/cases/in_distribution.json", "rodforesight/policies/plugin.py",
                 "rodforesight/policies/diffusion/weights/compact.safetensors",
                 "rodforesight/policies/world_models/anchored/weights/compact.safetensors"):
        assert must in names, must
    assert not any(n.startswith(("core/", "tests/", "rodforesight/tests")) for n in names)
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target),
                    str(wheel)], check=True)
    out = subprocess.run([sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(target)!r})\n"
                          + PROBE], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith(str(target))


def test_editable_install_imports_outside_repo(tmp_path):
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
