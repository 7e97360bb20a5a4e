"""``rodforesight view``: an episode as a Rerun recording to scrub in 3-D (needs ``rodforesight[viz]``)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rodforesight.core.cli.arguments import nonneg_int
from rodforesight.core.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand."""
    p = sub.add_parser("view", help="a Rerun recording of an episode: 3-D scene, camera views, decisions, errors")
    p.add_argument("target", metavar="RUN_DIR|CASE_JSON",
                   help="a run folder (rodforesight run / evaluate) or one of its cases/ID.json")
    p.add_argument("--case", action="append", help="only this case of a run folder (repeatable)")
    p.add_argument("--out", help="the .rrd to write (one case), or a folder (several; default RUN_DIR/view/)")
    p.add_argument("--spawn", action="store_true", help="open the Rerun viewer on the recording (needs a display)")
    p.add_argument("--still", metavar="PNG", help="also draw one time point as a picture (one case; matplotlib, "
                                                  "from the recording's data)")
    p.add_argument("--at", type=nonneg_int, metavar="T", help="the still's time point (default: the last decision)")
    p.set_defaults(func=run)


def _destination(out: str | None, run_dir: Path, case_id: str, several: bool) -> Path:
    if out is None:
        return run_dir / "view" / f"{case_id}.rrd"
    p = Path(out)
    if several or p.is_dir():
        return p / f"{case_id}.rrd"
    return p if p.suffix == ".rrd" else p.with_name(p.name + ".rrd")


def run(args: argparse.Namespace) -> int:
    """Write one recording per case and say where; open the viewer with ``--spawn``."""
    from rodforesight.core.evaluation.view_sources import case_result, case_sources, case_trace, run_config
    from rodforesight.core.evaluation.viewer import require_rerun, spawn_viewer, write_recording

    require_rerun()
    sources = case_sources(args.target, args.case)
    if args.still and len(sources) > 1:
        raise UserError(f"--still draws one case; {len(sources)} are selected (name one with --case)")
    config = run_config(sources[0].run_dir)
    written = []
    for src in sources:
        t0 = time.perf_counter()
        result = case_result(src)
        if not src.trace_path.is_file():
            print(f"{src.case_id}: no trace in {src.run_dir / 'traces'}; re-simulating the case to record one")
        trace, _ = case_trace(src, config, result)
        path = write_recording(result, trace, _destination(args.out, src.run_dir, src.case_id, len(sources) > 1),
                               config)
        written.append(path)
        size = path.stat().st_size / 1e6
        print(f"{src.case_id}: {path} ({len(result['steps']) + 1} time points, {size:.1f} MB, "
              f"{time.perf_counter() - t0:.1f} s)")
        if args.still:
            from rodforesight.core.evaluation.viewer_still import write_still

            print(f"still: {write_still(result, trace, args.still, config, args.at)}")
    if args.spawn:
        for path in written:
            if not spawn_viewer(path):
                print(f"no display here: open {path} with `rerun {path}` on a machine with one")
                break
    else:
        print(f"open with: rerun {written[0]}" + (" (one file per case)" if len(written) > 1 else ""))
    return 0
