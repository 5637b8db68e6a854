"""Figures of an actuator identification: measured against predicted force, and the re-simulated position.

:func:`fit_figure` draws, for the estimation record and optionally the cross-test record, the
force of the inverse model against the measured (decimated) force, and the position simulated by
the fitted model (closed loop when the record has its controller, else driven by the recorded
force) against the measured one, with their difference on a second axis.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:                                   # annotations only: plotting does not import identify
    from sysid.identify.actuator import ActuatorIdentifier, ActuatorRecord

__all__ = ["fit_figure"]


def fit_figure(est: ActuatorIdentifier, record: ActuatorRecord, validate: Optional[ActuatorRecord] = None) -> Figure:
    """Measured against predicted force, and measured against simulated position, one row per record.

    Parameters
    ----------
    est : ActuatorIdentifier
        Fitted.
    record : ActuatorRecord
        The estimation record (top row).
    validate : ActuatorRecord, optional
        The cross-test record (bottom row).
    """
    rows = [("fit", record)] + ([("cross-test", validate)] if validate is not None else [])
    fig = Figure(figsize=(12, 3.6 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), 2, squeeze=False)
    for (label, rec), (ax_f, ax_x) in zip(rows, axes):
        t, y, pred = est.predict_force(rec)
        sim = est.simulate(rec)
        ax_f.plot(t, y, lw=0.8, label="measured (decimated)")
        ax_f.plot(t, pred, lw=0.8, label="IDIM prediction")
        if sim.closed_loop:
            ax_f.plot(sim.t, sim.force, lw=0.6, alpha=0.6, label="closed-loop simulation")
        err = np.linalg.norm(y - pred) / np.linalg.norm(y)
        ax_f.set(title=f"{label}: force, {rec.name} (relative error {100 * err:.2f} %)", xlabel="t [s]",
                 ylabel="force [N]")
        ax_f.legend(fontsize=8, loc="upper right")
        how = "closed loop" if sim.closed_loop else "driven by the recorded force"
        ax_x.plot(rec.t, rec.position, lw=0.8, label="measured")
        ax_x.plot(sim.t, sim.position, lw=0.8, ls="--", label=f"simulated ({how})")
        ax_x.set(title=f"{label}: position, {rec.name}", xlabel="t [s]", ylabel="position [m]")
        ax_e = ax_x.twinx()
        ax_e.plot(rec.t, 1e3 * (rec.position - sim.position), lw=0.5, color="0.5", label="measured - simulated")
        ax_e.set_ylabel("position error [mm]", color="0.4")
        lines = ax_x.get_lines() + ax_e.get_lines()
        ax_x.legend(lines, [ln.get_label() for ln in lines], fontsize=8, loc="upper right")
    return fig
