"""The trial fit as one typed call: a dataset folder and a parameter set in, the outcome and its files out.

:func:`fit_dataset` loads a dataset folder, fits it (:class:`sysid.identify.trial_fit.TrialFitter`
with the settings of :class:`FitOptions`) and returns a :class:`FitOutcome`, whose
:meth:`~FitOutcome.write` writes, all or nothing (:class:`sysid._cli.AtomicOutputs`), the run
folder of ``python -m sysid.fit``:

* ``params.yaml``: the fitted, complete parameter set (loadable by :func:`sysid.model.params.load_params`);
* ``report.json``: :mod:`sysid.identify.report`, plus ``dataset`` and ``config``;
* ``tracking.png`` and ``trials.png``: :mod:`sysid.plotting.fit`.

Errors name the parameter (``fit: parameter 'x' does not exist``, ``dataset_dir: ... is not a
folder``); the command line (:mod:`sysid.fit`) puts its flags in their place.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import yaml

from sysid._cli import AtomicOutputs, check_run_folder, json_ready
from sysid._errors import InputError
from sysid.data.dataset import DatasetWarning
from sysid.identify.trial_fit import DEFAULT_FIT, TrialFitter
from sysid.model.params import CatapultParams
from sysid.plotting.fit import plot_tracking, plot_trials

__all__ = ["FitOptions", "FitOutcome", "fit_dataset"]

PathLike = Union[str, Path]


@dataclass(frozen=True)
class FitOptions:
    """Settings of :func:`fit_dataset` (those of ``python -m sysid.fit``; :class:`TrialFitter` has more).

    Attributes
    ----------
    fit : tuple of str
        Dotted names of the fitted parameters.
    friction : str or None
        ``coulomb`` or ``stribeck``; None keeps the parameter set's law.
    exclude_below : float or None
        Profiles whose median recorded launch rate is below this [rad/s] are scored, not fitted.
    bounds : mapping
        ``{name: (lo, hi)}`` [SI]; default ``start / 5 .. start * 5``.
    n_starts : int
        Optimiser starts.
    progress : bool
        Progress bars on stderr (loading, fit evaluations).
    weights : mapping
        ``{folder name: weight}`` of the trials of several folders (:class:`TrialFitter`'s ``weights``).
    """

    fit: tuple[str, ...] = DEFAULT_FIT
    friction: Optional[str] = None
    exclude_below: Optional[float] = None
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    n_starts: int = 2
    progress: bool = False
    weights: Mapping[str, float] = field(default_factory=dict)

    def fitter(self, params: CatapultParams) -> TrialFitter:
        """The :class:`TrialFitter` of these settings on ``params`` (checks them: one-line ``FitError``)."""
        return TrialFitter(params, tuple(self.fit), friction=self.friction, exclude_below=self.exclude_below,
                           bounds=dict(self.bounds), n_starts=self.n_starts, progress=self.progress,
                           weights=dict(self.weights))


@dataclass(frozen=True, eq=False)
class FitOutcome:
    """A finished trial fit (:func:`fit_dataset`).

    Attributes
    ----------
    fitter : TrialFitter
        The fitted estimator (``params_``, ``report_``, ...).
    report : dict
        ``fitter.report_`` plus ``dataset`` and ``config`` (what ``report.json`` holds).
    dataset_dir : Path
        The dataset folder (resolved; never written).
    warnings : tuple of str
        The loader's warnings (rejected trials).
    """

    fitter: TrialFitter
    report: dict
    dataset_dir: Path
    warnings: tuple[str, ...] = ()

    @property
    def params(self) -> CatapultParams:
        """The fitted, complete parameter set."""
        return self.fitter.params_

    @property
    def converged(self) -> bool:
        return bool(self.report["converged"])

    def params_yaml(self) -> str:
        """Text of ``params.yaml``."""
        return "# fitted by python -m sysid.fit\n" + yaml.safe_dump(self.params.to_dict(), sort_keys=False)

    def report_json(self) -> str:
        """Text of ``report.json`` (NaN and inf as null)."""
        return json.dumps(json_ready(self.report), indent=2, allow_nan=False) + "\n"

    def write(self, out_dir: PathLike, *, force: bool = False) -> list[Path]:
        """Write the run folder (module notes) all or nothing; returns the files.

        Raises :class:`~sysid.InputError` when ``out_dir`` lies inside the dataset, or exists and
        is not empty unless ``force``.
        """
        out = Path(out_dir)
        check_run_folder(out, self.dataset_dir, force=force, tool="fit", out_name="out_dir", force_name="force=True")
        params_yaml, text = self.params_yaml(), self.report_json()
        with AtomicOutputs() as ao:
            ao.stage(out / "params.yaml", lambda p: p.write_text(params_yaml), "params.yaml")
            ao.stage(out / "report.json", lambda p: p.write_text(text), "report.json")
            ao.stage(out / "tracking.png", lambda p: plot_tracking(self.fitter, p), "tracking.png")
            ao.stage(out / "trials.png", lambda p: plot_trials(self.fitter, p), "trials.png")
        return [out / n for n in ("params.yaml", "report.json", "tracking.png", "trials.png")]

    def summary(self) -> str:
        """One line: convergence, cost, estimates with standard errors, and the regime."""
        rep = self.report
        est = ", ".join(f"{n}={v['value']:.4g}±{v['std']:.2g}" for n, v in rep["estimates"].items())
        return (f"{'converged' if rep['converged'] else 'NOT converged'}, cost {rep['cost']:.4g}, "
                f"{est}; {rep['regime']['summary']}")


def fit_dataset(dataset_dir: PathLike, params: CatapultParams, options: FitOptions = FitOptions(), *,
                config: Optional[PathLike] = None) -> FitOutcome:
    """Load the dataset folder ``dataset_dir`` and fit ``params`` to it (module notes).

    Parameters
    ----------
    dataset_dir : str or Path, or a sequence of them
        A dataset folder (``manifest.csv``; ``datasets/README.md``), or several
        (:func:`sysid.data.sources.load_datasets`: ids ``<folder name>/<id>``).
    params : CatapultParams
        Start values and every fixed parameter.
    options : FitOptions
    config : str or Path or None
        Where ``params`` came from (recorded in the report).

    Raises
    ------
    FitError, InputError
        One line naming the parameter: bad options, not a folder, no usable trial, every profile excluded.
    """
    from sysid.data.sources import load_datasets

    fitter = options.fitter(params)
    folders = [dataset_dir] if isinstance(dataset_dir, (str, Path)) else list(dataset_dir)
    for f in folders:
        if not Path(f).resolve().is_dir():
            raise InputError(f"dataset_dir: {f} is not a folder")
    root = Path(folders[0]).resolve()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DatasetWarning)
        ds = load_datasets([Path(f).resolve() for f in folders], progress=options.progress, what="dataset_dir")
    fitter.fit(ds)
    report = dict(fitter.report_)
    report["dataset"] = str(dataset_dir) if len(folders) == 1 else [str(f) for f in folders]
    if len(folders) > 1:
        report["sources"] = [s.to_dict() for s in ds.sources]
    report["config"] = None if config is None else str(config)
    return FitOutcome(fitter=fitter, report=report, dataset_dir=root,
                      warnings=tuple(str(w.message) for w in caught))
