"""The campaign spec (YAML): which scenarios, seeds and profiles to fly, and how long each run may take.

```
scenarios: [default, obstacles, my_scenarios/park.yaml]   # shipped names or files
seeds: {from: 0, count: 50}                               # or a list: [0, 1, 2]
duration_s: 30                                            # optional: scenario seconds of every run
run_timeout_s: 600                                        # optional: wall seconds one run may take
profiles:                                                 # optional: named overrides (scenario-file keys)
  - {name: base}
  - {name: late, perception: {latency_s: 0.3}}
```

A profile's mappings merge into the scenario's, its lists replace the scenario's (as `extends` does);
every scenario × profile is validated through the scenario loader, so a profile key means what it means
in a scenario file. `check_spec` lists every problem at once, each with its key path.
"""
from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from neo_flight.errors import NeoFlightError, ScenarioError
from sim_sitl.scenario import Scenario, _resolve, load_scenario

__all__ = ["CampaignSpecError", "Profile", "RunKey", "CampaignSpec", "parse_spec", "load_spec", "check_spec"]

SPEC_KEYS = ("scenarios", "seeds", "duration_s", "run_timeout_s", "profiles")
#: Profile (and so run-folder) names: letters, digits, `_` and `.` (the `-` separates the folder name's parts).
_NAME_RE = re.compile(r"^[A-Za-z0-9_.]+$")
#: The profile every run gets when the spec names none.
BASE_PROFILE = "base"


class CampaignSpecError(NeoFlightError):
    """A campaign spec is invalid; `problems` lists every problem, each starting with its key path."""

    def __init__(self, problems: list[str], source: str | None = None) -> None:
        self.problems = list(problems)
        head = f"invalid campaign spec{f' {source}' if source else ''}"
        super().__init__(head + ":\n  - " + "\n  - ".join(self.problems))


@dataclass(frozen=True)
class Profile:
    name: str
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RunKey:
    """One run of a campaign: its folder is `runs/<scenario>-<profile>-<seed>-<file hash>`."""

    scenario: str  # the scenario's name
    source: str  # the scenario file
    file_hash: str  # short sha256 of the scenario file's bytes
    profile: str
    seed: int

    @property
    def dir_name(self) -> str:
        return f"{self.scenario}-{self.profile}-{self.seed}-{self.file_hash}"


@dataclass(frozen=True)
class CampaignSpec:
    scenarios: list[str]
    seeds: list[int]
    profiles: list[Profile]
    duration_s: float | None = None
    run_timeout_s: float | None = None
    source: str | None = None
    #: scenario entry -> (name, file, short hash)
    resolved: dict = field(default_factory=dict)

    def runs(self) -> list[RunKey]:
        """Every run, in a fixed order (scenario, profile, seed)."""
        out = []
        for entry in self.scenarios:
            name, src, h = self.resolved[entry]
            for prof in self.profiles:
                out.extend(RunKey(name, src, h, prof.name, seed) for seed in self.seeds)
        return out

    def profile(self, name: str) -> Profile:
        return next(p for p in self.profiles if p.name == name)

    def fingerprint(self) -> str:
        """Identifies the campaign: equal for the same grid, durations and scenario files' contents."""
        body = {"runs": [k.dir_name for k in self.runs()], "duration_s": self.duration_s,
                "run_timeout_s": self.run_timeout_s,
                "profiles": [{"name": p.name, **p.overrides} for p in self.profiles]}
        return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def to_json(self) -> dict:
        return {"scenarios": self.scenarios, "seeds": self.seeds, "duration_s": self.duration_s,
                "run_timeout_s": self.run_timeout_s, "source": self.source,
                "profiles": [{"name": p.name, **p.overrides} for p in self.profiles],
                "fingerprint": self.fingerprint()}


def file_hash(path: str | Path) -> str:
    """Short sha256 of a scenario file's bytes (keeps two files with the same scenario name apart)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:8]


def _number(v: Any, key: str, problems: list[str], lo_open: float = 0.0) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > lo_open or v != v or v == float("inf"):
        problems.append(f"{key}: got {v!r}, expected a finite number > {lo_open:g}")
        return None
    return float(v)


def _seeds(v: Any, problems: list[str]) -> list[int]:
    if isinstance(v, Mapping):
        for k in v:
            if k not in ("from", "count"):
                problems.append(f"seeds.{k}: unknown key (known keys: count, from)")
        start, count = v.get("from", 0), v.get("count")
        ok = True
        if isinstance(start, bool) or not isinstance(start, int) or start < 0:
            problems.append(f"seeds.from: got {start!r}, expected an integer >= 0")
            ok = False
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            problems.append(f"seeds.count: got {count!r}, expected an integer >= 1")
            ok = False
        return list(range(start, start + count)) if ok else []
    if not isinstance(v, list) or not v:
        problems.append(f"seeds: got {v!r}, expected a non-empty list of integers or {{from: 0, count: N}}")
        return []
    out = []
    for i, s in enumerate(v):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            problems.append(f"seeds[{i}]: got {s!r}, expected an integer >= 0")
        else:
            out.append(s)
    if len(set(out)) != len(out):
        problems.append(f"seeds: repeated seeds in {v!r}")
    return out


def _profiles(v: Any, problems: list[str]) -> list[tuple[int, Profile]]:
    """(index in the spec, profile) of every valid profile."""
    if v is None:
        return [(0, Profile(BASE_PROFILE))]
    if not isinstance(v, list) or not v:
        problems.append(f"profiles: got {v!r}, expected a non-empty list of {{name: ..., <scenario keys>}}")
        return []
    out, seen = [], set()
    for i, p in enumerate(v):
        if not isinstance(p, Mapping):
            problems.append(f"profiles[{i}]: got {p!r}, expected a mapping with a name")
            continue
        name = p.get("name")
        if not isinstance(name, str) or not _NAME_RE.match(name):
            problems.append(f"profiles[{i}].name: got {name!r}, expected letters, digits, '_' or '.'")
            continue
        if name in seen:
            problems.append(f"profiles[{i}].name: {name!r} is used by an earlier profile; names must be unique")
            continue
        seen.add(name)
        out.append((i, Profile(name, {k: val for k, val in p.items() if k != "name"})))
    return out


def _scenarios(v: Any, base: Path, problems: list[str]) -> dict:
    if not isinstance(v, list) or not v:
        problems.append(f"scenarios: got {v!r}, expected a non-empty list of scenario names or files")
        return {}
    resolved: dict = {}
    for i, entry in enumerate(v):
        if not isinstance(entry, str) or not entry:
            problems.append(f"scenarios[{i}]: got {entry!r}, expected a scenario name or a YAML file")
            continue
        p = Path(entry)
        target = base / p if not p.is_absolute() and p.suffix in (".yaml", ".yml") and (base / p).exists() else entry
        try:
            path = _resolve(target)
            sc = load_scenario(path)
        except ScenarioError as exc:
            problems.append(f"scenarios[{i}] ({entry}): {exc}")
            continue
        if entry in resolved:
            problems.append(f"scenarios[{i}]: {entry!r} is listed twice")
        resolved[entry] = (sc.name, str(path.resolve()), file_hash(path))
    names = [(r[0], r[2]) for r in resolved.values()]
    if len(set(names)) != len(names):
        problems.append("scenarios: two entries are the same scenario (same name and file contents)")
    return resolved


def parse_spec(data: Any, source: str | None = None, base_dir: Path | None = None) -> CampaignSpec:
    """Validate a spec mapping; raises `CampaignSpecError` listing every problem."""
    problems: list[str] = []
    if not isinstance(data, Mapping):
        raise CampaignSpecError([f"top level: got {type(data).__name__}, expected a mapping with {', '.join(SPEC_KEYS)}"],
                                source)
    for k in data:
        if k not in SPEC_KEYS:
            problems.append(f"{k}: unknown key (known keys: {', '.join(SPEC_KEYS)})")
    resolved = _scenarios(data.get("scenarios"), base_dir or Path("."), problems)
    seeds = _seeds(data.get("seeds"), problems) if "seeds" in data else []
    if "seeds" not in data:
        problems.append("seeds: required (a list, or {from: 0, count: N})")
    duration = _number(data.get("duration_s"), "duration_s", problems)
    timeout = _number(data.get("run_timeout_s"), "run_timeout_s", problems)
    indexed = _profiles(data.get("profiles"), problems)
    profiles = [p for _i, p in indexed]
    for entry, (name, src, _h) in resolved.items():
        for i, prof in indexed:
            try:
                scenario_with_profile(src, prof, duration)
            except ScenarioError as exc:
                detail = str(exc).split("\n", 1)[-1].replace("\n  - ", "\n    - ").strip()
                problems.append(f"profiles[{i}] ({prof.name}) on scenario {name}:\n    {detail}")
    if problems:
        raise CampaignSpecError(problems, source)
    return CampaignSpec(list(data["scenarios"]), seeds, profiles, duration, timeout, source, resolved)


def scenario_with_profile(source: str, profile: Profile, duration_s: float | None = None) -> Scenario:
    """The scenario of file `source` with the profile's overrides (and the campaign's duration) applied."""
    overrides = dict(profile.overrides)
    if duration_s is not None:
        overrides["duration_s"] = duration_s
    return load_scenario(source, overrides)


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a spec file."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CampaignSpecError([f"cannot read the spec file: {exc.strerror or exc}"], str(p)) from exc
    except yaml.YAMLError as exc:
        raise CampaignSpecError([f"not valid YAML: {exc}"], str(p)) from exc
    return parse_spec(data, str(p), p.parent)


def check_spec(path: str | Path) -> list[str]:
    """Every problem of a spec file (empty when it is valid)."""
    try:
        load_spec(path)
    except CampaignSpecError as exc:
        return exc.problems
    return []
