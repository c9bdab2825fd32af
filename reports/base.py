"""The report contract: what ``gps-train`` calls around training, and the registry of reports.

A report is selected by its config node (``Report.key``): it runs when the composed config
has that top-level node (``evaluation:``, ``rolling:``, ``returns:``), when ``analysis`` names
it (``analysis: energy_passive``), or always (``always = True``: the trajectory report). Its
hooks see one :class:`RunContext`: the config, the env, the algorithm, the run folder.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

from omegaconf import DictConfig, OmegaConf

__all__ = ["REPORTS", "Report", "RunContext", "reports_for"]

#: config key -> report class (registered when its class is defined)
REPORTS: dict[str, type[Report]] = {}


@dataclasses.dataclass
class RunContext:
    """What a report sees of a run.

    ``cfg``: the composed config; ``env``: the env the algorithm trained on (re-made with a
    planner's horizon where the planner chose it); ``algo``: the algorithm (its ``predict``,
    ``summary()``, ``plot_data()``, ``progress_unit``); ``run_dir``: the run folder;
    ``curves``: the learning-curve callbacks the reports gave, by report key."""

    cfg: DictConfig
    env: Any
    algo: Any
    run_dir: Path
    curves: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def plots(self) -> bool:
        """Whether figures are written (``output.plots``)."""
        return bool(self.cfg.output.plots)

    @property
    def seed(self) -> int:
        return int(self.cfg.seed)

    def make_env(self, **overrides: Any):
        """A fresh env of the experiment (``env.id``, ``env.kwargs``, ``overrides``), of the
        horizon the algorithm trained on."""
        from gpslab.algos.config import make_env

        horizon = getattr(getattr(self.env, "unwrapped", None), "horizon", None)
        if horizon is not None and "horizon" in (self.cfg.env.get("kwargs") or {}):
            overrides.setdefault("horizon", int(horizon))
        return make_env(self.cfg, **overrides)

    def node(self, key: str) -> dict[str, Any] | None:
        """The config node ``key`` as a plain dict (None when absent)."""
        raw = self.cfg.get(key)
        return None if raw is None else OmegaConf.to_container(raw, resolve=True)


class Report:
    """Base of the reports: every hook does nothing unless a report overrides it."""

    #: the config node (or ``analysis`` value) that selects the report
    key: ClassVar[str] = ""
    #: run for every experiment
    always: ClassVar[bool] = False
    #: hooks run in this order (the experiment's measure 0, the trajectory 10, analyses 20)
    order: ClassVar[int] = 0
    #: the settings record of the report's config node (None: the node has no settings)
    node_settings: ClassVar[type | None] = None

    def __init_subclass__(cls, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        if cls.key:
            REPORTS[cls.key] = cls

    def __init__(self, run: RunContext):
        self.run = run

    @property
    def ev(self):
        """The report's config node as its :attr:`node_settings` record."""
        return self.node_settings.from_dict(self.run.node(self.key))

    def check(self) -> None:
        """Check the report's config node before any work starts (``ValueError`` naming it)."""
        if self.node_settings is not None:
            self.ev  # noqa: B018  (builds and so validates it)

    def callback(self) -> Any:
        """A learning-curve callback for ``learn`` (SB3's kinds), or None."""
        return None

    def after_training(self) -> dict[str, Any]:
        """Measure the trained algorithm and write files; the fields for ``summary.json``."""
        return {}

    def evaluate(self) -> dict[str, Any]:
        """``mode=eval``: measure the algorithm without training; fields for ``summary.json``."""
        return {}


def reports_for(cfg: DictConfig) -> list[type[Report]]:
    """The report classes a config selects, in registry order; ``ValueError`` for an
    ``analysis`` that names no report."""
    import gpslab.reports.catalog  # noqa: F401  (registers the built-in reports)

    analysis = cfg.get("analysis")
    if analysis is not None and (analysis not in REPORTS or REPORTS[analysis].always):
        names = sorted(k for k, r in REPORTS.items() if not r.always)
        raise ValueError(f"analysis must be null or one of {names}, got {analysis!r}")
    chosen = [r for k, r in REPORTS.items()
              if r.always or k == analysis or (k in cfg and cfg.get(k) is not None)]
    return sorted(chosen, key=lambda r: r.order)
