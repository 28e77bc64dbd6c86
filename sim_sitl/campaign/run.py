"""Running a campaign: claim (or resume) the output folder, fly the unfinished runs, write the report.

`DIR/campaign-spec.json` records the spec a folder belongs to (its fingerprint: the run grid, durations,
profiles and the scenario files' hashes). Starting a campaign on a folder of the same spec resumes it:
finished runs (folders under their final name, which always hold the finished-run marker) are kept and
only the others are flown. A different spec, or a folder that is not a campaign's, is refused.
"""
from __future__ import annotations

import json
import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from neo_flight.run_dir import OutDirError, is_finished
from sim_sitl.campaign.executor import RUN_COMMAND, RunTask, read_outcome
from sim_sitl.campaign.spec import CampaignSpec

__all__ = ["CampaignResult", "run_campaign", "claim_out_dir", "SPEC_FILE"]

SPEC_FILE = "campaign-spec.json"
log = logging.getLogger(__name__)


@dataclass
class CampaignResult:
    out: Path
    outcomes: list[dict]
    resumed: int  # runs found finished on start
    flown: int  # runs flown by this call


def claim_out_dir(out: Path, spec: CampaignSpec) -> None:
    """Make `out` this campaign's folder, or check that it already is; raise `OutDirError` otherwise."""
    if out.exists() and not out.is_dir():
        raise OutDirError(f"--out {out}: is an existing file, not a folder; give a folder path")
    mine = spec.to_json()
    spec_path = out / SPEC_FILE
    if spec_path.exists():
        try:
            theirs = json.loads(spec_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise OutDirError(f"--out {out}: {SPEC_FILE} is unreadable ({exc}); give a new folder") from exc
        if theirs.get("fingerprint") != mine["fingerprint"]:
            raise OutDirError(
                f"--out {out} holds a different campaign (spec {theirs.get('source')}, fingerprint "
                f"{theirs.get('fingerprint')}; this spec's is {mine['fingerprint']}): its scenarios, seeds, "
                f"profiles, duration or scenario files differ. Give a new --out folder to run this spec, "
                f"or the original spec to resume that campaign")
        return
    if out.is_dir() and any(out.iterdir()):
        raise OutDirError(f"--out {out}: the folder is not empty and holds no campaign; give an empty or new folder")
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
        tmp = spec_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(mine, indent=1, sort_keys=True), encoding="utf-8")
        os.replace(tmp, spec_path)
    except OSError as exc:
        raise OutDirError(f"--out {out}: cannot write there ({exc.strerror or exc}); choose a folder you can "
                          f"write to") from exc


def _sweep(runs_dir: Path) -> None:
    """Remove what killed workers left: temporary run folders and any final-named folder without a marker."""
    for child in runs_dir.iterdir():
        if child.name.startswith(".tmp-") or (child.is_dir() and not is_finished(child, RUN_COMMAND)):
            log.info("removing the unfinished run folder %s", child)
            shutil.rmtree(child, ignore_errors=True)


def run_campaign(spec: CampaignSpec, out: str | Path, workers: int, ray: str | None = None,
                 on_plan: Callable[[int, int], None] | None = None,
                 on_start: Callable[[RunTask], None] | None = None,
                 on_done: Callable[[dict], None] | None = None) -> CampaignResult:
    """Fly every unfinished run of `spec` into `out` (local pool, or Ray when `ray` is given)."""
    out = Path(out)
    claim_out_dir(out, spec)
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    _sweep(runs_dir)
    done, todo = [], []
    for key in spec.runs():
        d = runs_dir / key.dir_name
        if is_finished(d, RUN_COMMAND):
            done.append(read_outcome(d))
        else:
            todo.append(RunTask(key, spec.profile(key.profile), str(runs_dir.resolve()), spec.duration_s,
                                spec.run_timeout_s))
    if on_plan:
        on_plan(len(done), len(todo))
    start = on_start or (lambda t: None)
    finish = on_done or (lambda o: None)
    if not todo:
        flown = []
    elif ray:
        from sim_sitl.campaign.ray_backend import run_ray

        flown = run_ray(todo, ray, workers, start, finish)
    else:
        from sim_sitl.campaign.local_pool import run_local

        flown = run_local(todo, workers, start, finish)
    by_dir = {o["dir"]: o for o in done + flown}
    ordered = [by_dir[f"runs/{k.dir_name}"] for k in spec.runs() if f"runs/{k.dir_name}" in by_dir]
    return CampaignResult(out, ordered, len(done), len(flown))
