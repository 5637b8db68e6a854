"""The recording plan of an exported table: its profiles as a dataset manifest, to be recorded.

The next round of the pipeline learns from recordings of exactly the profiles the table plays
(:mod:`learned.orchestration.rounds`). :func:`record_plan` turns an exported ``profiles.json``
into a folder ``record/`` that becomes a dataset once its trials are recorded:

``manifest.csv``
    The dataset manifest (``datasets/README.md``), one row per trial to record: ``trial_id``
    ``<profile>_t<k>`` (``k = 1 .. trials``), ``profile_id`` ``t<index>`` (the table's row, 3
    digits), ``file`` ``trials/<trial_id>.csv.gz`` (not there yet), ``fps``, ``profile_kind``
    ``knots`` with ``knot_dt_s`` and ``knots_N`` the forces the firmware delivers
    (``knots_counts * newtons_per_count`` [N], exactly as :mod:`learned.deploy.closed_loop`
    replays them), ``notes``.
``plan.csv``
    Per profile: ``profile_id, index, target_omega_rad_s, target_t_launch_s, aim_omega_rad_s,
    aim_t_launch_s, predicted_omega_rad_s, predicted_t_launch_s, trials, model_hash``. The target
    is what the table promises; the aim is what its knots were solved for (the target itself in a
    first round; moved by an iterative-learning correction in later ones); the prediction is the
    model's for the quantised knots. The next round reads it from the recordings folder.
``README.md``
    How to record it: on the hardware (``python -m learned.play`` each profile ``trials`` times,
    film it, import the films with ``python -m sysid.import_tracks`` into ``trials/`` under the
    manifest's names, copy ``plan.csv``), or on the virtual rig (``python -m sysid.rig --plan
    record/ --out DIR``).

The files are byte-identical for identical inputs and written atomically (all or none).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping
from pathlib import Path
from typing import Optional

from sysid._cli import AtomicOutputs
from sysid._errors import InputError
from sysid.data.format import MANIFEST, MANIFEST_COLUMNS, ProfileSpec
from sysid.data.sources import PLAN_FILE

__all__ = ["PLAN_COLUMNS", "RECORD_DIR", "DEFAULT_TRIALS", "record_plan", "profile_name"]

RECORD_DIR = "record"
DEFAULT_TRIALS = 3
PLAN_COLUMNS = ("profile_id", "index", "target_omega_rad_s", "target_t_launch_s", "aim_omega_rad_s", "aim_t_launch_s",
                "predicted_omega_rad_s", "predicted_t_launch_s", "trials", "model_hash")
FPS = 6000.0


def profile_name(index: int) -> str:
    """The plan's profile id of table row ``index`` (``t007``)."""
    return f"t{int(index):03d}"


def _num(v) -> str:
    if v is None:
        return ""
    s = repr(float(v))
    return s[:-2] if s.endswith(".0") else s


def _readme(doc: Mapping, trials: int) -> str:
    return f"""# Recording plan of an exported table (to record)

The {len(doc['profiles'])} profiles of the table `profiles.json` (model hash {doc.get('model_hash')}),
{trials} trials each: `manifest.csv` is the dataset manifest of the recordings to make, `plan.csv`
says which target each profile is and what its knots were solved for.

On the hardware: play each profile {trials} times (`python -m learned.play --port PORT --table ..
--profile INDEX`), film it at {FPS:g} fps, import the films (`python -m sysid.import_tracks`) as
`trials/<trial_id>.csv.gz` of this manifest (a synchronised trigger, `t_trigger_s`, is worth it),
and copy `plan.csv` next to the manifest. On the virtual rig: `python -m sysid.rig --plan THIS_FOLDER
--out DIR` (the pipeline's `--rounds` does it). Then run the pipeline again with `--dataset BASE
--dataset DIR`.
"""


def record_plan(doc: Mapping, out_dir: str | Path, *, trials: int = DEFAULT_TRIALS,
                aims: Optional[Mapping[int, tuple[float, float]]] = None, fps: float = FPS) -> Path:
    """Write the recording plan of the exported table ``doc`` (``profiles.json``'s content) into ``out_dir``.

    Parameters
    ----------
    doc
        The export's document (``profiles``, ``knot_dt_s``, ``newtons_per_count``, ``model_hash``).
    out_dir
        The plan folder (``RUN/export/record``); created, its three files replaced together.
    trials
        Trials to record per profile (1-100).
    aims
        ``{table index: (omega [rad/s], t [s])}`` the knots were solved for, where that is not the
        target (a corrected round); default: the targets.
    fps
        The camera frame rate of the manifest [1/s].

    Returns
    -------
    pathlib.Path
        ``out_dir``.
    """
    if not 1 <= int(trials) <= 100:
        raise InputError(f"record plan: trials must be between 1 and 100, got {trials}")
    profiles = doc.get("profiles") or []
    if not profiles:
        raise InputError("record plan: the table has no profiles")
    npc, dt = float(doc["newtons_per_count"]), float(doc["knot_dt_s"])
    aims = dict(aims or {})
    man, plan = io.StringIO(), io.StringIO()
    wm, wp = csv.writer(man, lineterminator="\n"), csv.writer(plan, lineterminator="\n")
    wm.writerow([*MANIFEST_COLUMNS, "notes"])
    wp.writerow(PLAN_COLUMNS)
    for i, pr in enumerate(profiles):
        idx = int(pr.get("index", i))
        pid = profile_name(idx)
        spec = ProfileSpec("knots", knot_dt_s=dt, knots_N=tuple(float(c) * npc for c in pr["knots_counts"]))
        mf = spec.manifest_fields()
        w, t = float(pr["target_omega_rad_s"]), float(pr["target_t_launch_s"])
        note = f"to record: table {doc.get('model_hash')} profile {idx}, target {w:.4g} rad/s at {t * 1e3:.4g} ms"
        for k in range(1, int(trials) + 1):
            tid = f"{pid}_t{k}"
            wm.writerow([tid, pid, f"trials/{tid}.csv.gz", f"{fps:g}", "knots", "", "", "", mf["knot_dt_s"],
                         mf["knots_N"], note])
        aim = aims.get(idx, (w, t))
        pred = pr.get("predicted") or {}
        wp.writerow([pid, idx, _num(w), _num(t), _num(aim[0]), _num(aim[1]), _num(pred.get("omega_launch_rad_s")),
                     _num(pred.get("t_launch_s")), int(trials), doc.get("model_hash") or ""])
    out = Path(out_dir)
    texts = {MANIFEST: man.getvalue(), PLAN_FILE: plan.getvalue(), "README.md": _readme(doc, int(trials))}
    with AtomicOutputs() as ao:
        for name, text in texts.items():
            ao.stage(out / name, lambda p, text=text: p.write_text(text, encoding="utf-8"), what="record plan")
    return out
