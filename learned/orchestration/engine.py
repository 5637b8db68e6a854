"""A resumable pipeline of stages: content hashes, atomic stage folders, resume and invalidation.

The engine runs :class:`Stage` objects in dependency order inside one run folder and knows
nothing of what the stages compute.

* A stage's **input hash** is the SHA-256 of its name, its settings (canonical JSON), the bytes of
  its input files and the output hashes of the stages it depends on.
* A stage runs in a temporary sibling folder ``RUN_DIR/.<name>.tmp-<pid>``; its ``stage.json``
  (input hash, SHA-256 of every output file, wall time, summary) is written there last,
  atomically, and the folder is then renamed into place. A stage that raises leaves no folder
  and no ``stage.json`` (the temporary folder is removed; one left by a killed process is removed
  on the next start). When a stage starts, the ``stage.json`` of every stage downstream of it is
  removed first, so a run killed later never leaves a dependent that a later run would trust.
* With ``resume`` a stage is skipped when its ``stage.json`` records the current input hash and
  its output files still have their recorded hashes; anything else (missing, corrupt, changed
  input or settings) reruns that stage and every stage that depends on it. Without ``resume``
  every stage runs.

Public API: :class:`Stage`, :class:`StageContext`, :class:`StageResult`, :class:`Pipeline`,
:func:`file_sha256`, :data:`STAGE_FILE`, :data:`ACTIVE_STAGE`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from sysid._cli import AtomicOutputs, json_ready
from sysid._errors import InputError

__all__ = ["Stage", "StageContext", "StageResult", "Pipeline", "file_sha256", "STAGE_FILE", "ACTIVE_STAGE"]

STAGE_FILE = "stage.json"
_TMP_MARK, _OLD_MARK = ".tmp-", ".old-"

#: Stage being run right now (its name; None outside a stage): lets tests audit who reads what.
ACTIVE_STAGE: Optional[str] = None


# ============================================================================ hashing
def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _canonical(obj: Any) -> str:
    return json.dumps(json_ready(obj), sort_keys=True, separators=(",", ":"), default=str)


def _folder_hashes(root: Path) -> dict[str, str]:
    """``{relative posix path: sha256}`` of every file under ``root`` except ``stage.json``."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            rel = p.relative_to(root).as_posix()
            if rel != STAGE_FILE:
                out[rel] = file_sha256(p)
    return out


def _outputs_hash(outputs: Mapping[str, str]) -> str:
    return hashlib.sha256(_canonical(dict(sorted(outputs.items()))).encode()).hexdigest()


# ============================================================================ stages
@dataclass(frozen=True)
class Stage:
    """One step of the pipeline.

    Parameters
    ----------
    name : str
        Folder name inside the run folder (letters, digits, ``_``).
    run : callable
        ``run(ctx) -> dict | None``: writes its outputs under ``ctx.out`` (a temporary folder) and
        returns a JSON-ready summary (kept in ``stage.json``).
    deps : tuple of str
        Stages whose outputs it reads (they must come earlier).
    inputs : callable or sequence
        External input files, as ``(label, path)`` pairs (or a callable returning them); their
        bytes enter the input hash. ``label`` names the file independently of where it lies.
    settings : mapping
        Settings of this stage (enter the input hash).
    """

    name: str
    run: Callable[["StageContext"], Optional[dict]]
    deps: tuple[str, ...] = ()
    inputs: Any = ()
    settings: Mapping[str, Any] = field(default_factory=dict)

    def input_files(self) -> list[tuple[str, Path]]:
        items = self.inputs() if callable(self.inputs) else self.inputs
        return [(str(label), Path(path)) for label, path in items]


@dataclass
class StageContext:
    """What a running stage sees: its temporary output folder and its upstream stages' folders."""

    name: str
    out: Path
    run_dir: Path
    settings: Mapping[str, Any]
    progress: bool
    records: dict[str, dict]

    def dep(self, name: str) -> Path:
        """Final folder of an upstream stage."""
        return self.run_dir / name

    def record(self, name: str) -> dict:
        """``stage.json`` content of an upstream stage."""
        return self.records[name]

    def log(self, message: str) -> None:
        """One line ``[stage] message`` on stderr."""
        sys.stderr.write(f"[{self.name}] {message}\n")
        sys.stderr.flush()


@dataclass
class StageResult:
    """What :meth:`Pipeline.run` did with one stage: ``status`` ``"ran"`` or ``"skipped"``, its
    wall time [s] (the recorded one when skipped), its ``stage.json`` record and why it ran."""

    name: str
    status: str          # "ran" or "skipped"
    wall_time_s: float
    record: dict
    reason: str = ""


class Pipeline:
    """Runs :class:`Stage` objects in order, with content-hash resume (module notes).

    Parameters
    ----------
    stages : sequence of Stage
        In dependency order.
    run_dir : path
        The run folder.
    resume : bool
        Skip stages whose ``stage.json`` matches their input hash and outputs.
    progress : bool
        tqdm bar over the stages (stderr).
    """

    def __init__(self, stages: Sequence[Stage], run_dir: str | os.PathLike, *, resume: bool = False,
                 progress: bool = True):
        names: list[str] = []
        for st in stages:
            if not st.name or not st.name.replace("_", "").isalnum():
                raise ValueError(f"Pipeline: bad stage name {st.name!r}")
            if st.name in names:
                raise ValueError(f"Pipeline: stage {st.name!r} twice")
            for d in st.deps:
                if d not in names:
                    raise ValueError(f"Pipeline: stage {st.name!r} depends on {d!r}, which does not come before it")
            names.append(st.name)
        self.stages = list(stages)
        self.run_dir = Path(run_dir)
        self.resume = bool(resume)
        self.progress = bool(progress)

    # ------------------------------------------------------------------ helpers
    def _dependents(self, name: str) -> list[str]:
        out, frontier = [], {name}
        for st in self.stages:
            if frontier & set(st.deps):
                out.append(st.name)
                frontier.add(st.name)
        return out

    def input_hash(self, stage: Stage, records: Mapping[str, dict]) -> tuple[str, dict]:
        files = {}
        for label, path in stage.input_files():
            if not path.is_file():
                raise InputError(f"{stage.name}: input file {str(path)!r} ({label}) does not exist")
            files[label] = file_sha256(path)
        doc = {"stage": stage.name, "settings": dict(stage.settings), "files": files,
               "upstream": {d: records[d]["outputs_hash"] for d in stage.deps}}
        return hashlib.sha256(_canonical(doc).encode()).hexdigest(), files

    def read_record(self, name: str) -> Optional[dict]:
        p = self.run_dir / name / STAGE_FILE
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError):
            return None
        return rec if isinstance(rec, dict) else None

    def verify(self, name: str, rec: Optional[dict], input_hash: str) -> str:
        """Why the finished stage ``name`` cannot be trusted ('' when it can)."""
        if rec is None:
            return "not done"
        if rec.get("input_hash") != input_hash:
            return "inputs changed"
        outputs = rec.get("outputs")
        if not isinstance(outputs, dict):
            return "stage.json without outputs"
        folder = self.run_dir / name
        for rel, sha in outputs.items():
            p = folder / rel
            if not p.is_file():
                return f"output {rel} missing"
            if file_sha256(p) != sha:
                return f"output {rel} changed"
        return ""

    def _clean_temporaries(self) -> None:
        if not self.run_dir.is_dir():
            return
        for p in self.run_dir.iterdir():
            if p.name.startswith(".") and (_TMP_MARK in p.name or _OLD_MARK in p.name) and p.is_dir():
                shutil.rmtree(p, ignore_errors=True)

    def _invalidate(self, names: Sequence[str]) -> None:
        for n in names:
            with contextlib.suppress(FileNotFoundError):
                (self.run_dir / n / STAGE_FILE).unlink()

    # ------------------------------------------------------------------ run
    def run(self) -> list[StageResult]:
        """Run (or skip) every stage in order; returns one :class:`StageResult` per stage."""
        global ACTIVE_STAGE
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._clean_temporaries()
        records: dict[str, dict] = {}
        rerun: set[str] = set()
        results: list[StageResult] = []
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(self.stages), desc="pipeline", unit="stage", file=sys.stderr, leave=True)
        try:
            for st in self.stages:
                if bar is not None:
                    bar.set_description(f"pipeline: {st.name}")
                ih, files = self.input_hash(st, records)
                reason = ""
                if not self.resume:
                    reason = "no --resume"
                elif rerun & set(st.deps):
                    reason = "upstream rerun"
                else:
                    reason = self.verify(st.name, self.read_record(st.name), ih)
                if not reason:
                    rec = self.read_record(st.name)
                    records[st.name] = rec
                    results.append(StageResult(st.name, "skipped", float(rec.get("wall_time_s", 0.0)), rec))
                    sys.stderr.write(f"[pipeline] {st.name}: up to date, skipped\n")
                else:
                    sys.stderr.write(f"[pipeline] {st.name}: running ({reason})\n")
                    self._invalidate([st.name, *self._dependents(st.name)])
                    ACTIVE_STAGE = st.name
                    try:
                        rec = self._run_one(st, ih, files, records)
                    finally:
                        ACTIVE_STAGE = None
                    records[st.name] = rec
                    rerun.add(st.name)
                    results.append(StageResult(st.name, "ran", rec["wall_time_s"], rec, reason))
                    sys.stderr.write(f"[pipeline] {st.name}: done in {rec['wall_time_s']:.1f} s\n")
                sys.stderr.flush()
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return results

    def _run_one(self, st: Stage, ih: str, files: dict, records: dict) -> dict:
        final = self.run_dir / st.name
        tmp = self.run_dir / f".{st.name}{_TMP_MARK}{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            ctx = StageContext(st.name, tmp, self.run_dir, st.settings, self.progress, records)
            summary = st.run(ctx) or {}
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            outputs = _folder_hashes(tmp)
            rec = {"stage": st.name, "input_hash": ih, "inputs": files, "upstream": list(st.deps),
                   "settings": dict(st.settings), "outputs": outputs, "outputs_hash": _outputs_hash(outputs),
                   "wall_time_s": wall, "cpu_time_s": cpu, "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   "summary": summary}
            text = json.dumps(json_ready(rec), indent=1, allow_nan=False) + "\n"
            with AtomicOutputs() as ao:                      # written last, atomically
                ao.stage(tmp / STAGE_FILE, lambda p: p.write_text(text), STAGE_FILE)
            old = None
            if final.exists():
                old = self.run_dir / f".{st.name}{_OLD_MARK}{os.getpid()}"
                os.replace(final, old)
            os.replace(tmp, final)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return json.loads((final / STAGE_FILE).read_text())
