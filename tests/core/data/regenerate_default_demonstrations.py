"""Rewrite ``default_demonstrations.json``, the fingerprints the default-collection regression test holds.

Run it only when the default world changes on purpose (physics, perception, the observation rule), and
say so in the commit: ``.venv/bin/python tests/core/data/regenerate_default_demonstrations.py``.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

HERE = Path(__file__).parent


def main() -> None:
    """Collect the reference trajectories and write their fingerprints."""
    spec = importlib.util.spec_from_file_location("collect_test", HERE / "test_collect_diameters_fulltask.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = {}
    for index, (overrides, _) in sorted(mod.REFERENCE.items()):
        cfg = mod.load_config(overrides=overrides)
        case = mod.demo_case(index, cfg.cases, cfg.seed)
        res = mod.collect_job(mod.CollectJob(index, case.to_dict(), cfg.to_dict(), mod.val_cells(cfg.cases, cfg.seed)))
        samples = res.pop("samples")
        info = samples.pop("info")
        out[str(index)] = {"samples": mod.fingerprint(samples), "info": mod.fingerprint(info),
                           "record": mod.fingerprint(res)}
    (HERE / "default_demonstrations.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {HERE / 'default_demonstrations.json'}")


if __name__ == "__main__":
    main()
