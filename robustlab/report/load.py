"""Read a run folder (``runs/<study>/``) into the frames and dicts a report is computed from."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from robustlab.results import (
    CURVE_COLUMNS,
    EPISODE_COLUMNS,
    SEARCH_RESULT_COLUMNS,
    SWEEP,
    with_episode_defaults,
)

MARGIN_KEYS = (
    "gain_margin",
    "gain_margin_db",
    "lower_gain_margin",
    "phase_margin_deg",
    "crossover_rad_s",
    "delay_margin_s",
    "delay_margin_steps",
    "input_delay_holds_steps",
    "input_delay_breaks_steps",
    "measurement_delay_holds_steps",
    "measurement_delay_breaks_steps",
)


@dataclass(frozen=True)
class RunData:
    """Everything a report reads from one run folder."""

    run_dir: Path
    manifest: dict[str, Any]
    episodes: pd.DataFrame
    """One row per evaluation episode, columns of ``EPISODE_COLUMNS``."""
    curves: pd.DataFrame
    """Learning curves, columns of ``CURVE_COLUMNS`` (empty if no agent learns)."""
    margins: pd.DataFrame = field(default_factory=pd.DataFrame)
    """One row per (agent, train_seed) with stability margins; empty if none are recorded."""
    searches: pd.DataFrame = field(default_factory=pd.DataFrame)
    """``searches.parquet``: one bracket per agent, seed, search and side; empty if none."""
    trained_steps: dict[tuple[str, int], int] = field(default_factory=dict)
    """(agent, train_seed) -> the environment steps its model was trained on, as training
    recorded it in ``policy.json`` (``stop_at`` runs record it); missing where not recorded."""

    @property
    def sweep_episodes(self) -> pd.DataFrame:
        """The rows of kind ``"sweep"`` (nominal and sweep levels): the only ones robustness
        curves, areas and comparisons are computed from; search probes are not."""
        return self.episodes[self.episodes["kind"] == SWEEP]

    @property
    def study(self) -> str:
        return str(self.manifest.get("study") or self.manifest.get("spec", {}).get("name", "study"))

    @property
    def spec(self) -> dict[str, Any]:
        return self.manifest.get("spec", {})

    @property
    def sweeps(self) -> list[dict[str, Any]]:
        return list(self.spec.get("sweeps") or [])

    @property
    def agents(self) -> list[dict[str, Any]]:
        return list(self.spec.get("agents") or [])

    @property
    def level_labels(self) -> dict[str, dict[str, str]]:
        """Profile sweeps: condition -> {level as "0", "1", ...: profile name}."""
        return dict(self.manifest.get("level_labels") or {})


def _read_table(path: Path, columns: dict[str, str], what: str) -> pd.DataFrame:
    if not path.exists():
        return pd.DataFrame({c: pd.Series(dtype=t) for c, t in columns.items()})
    frame = pd.read_parquet(path)
    if columns is EPISODE_COLUMNS:
        frame = with_episode_defaults(frame)  # tables written before ``kind`` are all sweeps
    if columns is SEARCH_RESULT_COLUMNS and "fixed" not in frame.columns:
        frame = frame.assign(fixed="{}")  # written before crossed searches: one factor each
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"{path}: {what} lacks columns {missing}; expected {list(columns)}")
    return frame.astype(columns)


def read_margins(run_dir: Path, models: dict[str, dict[str, str]]) -> pd.DataFrame:
    """Stability margins from ``models/<agent>/seed_<s>/policy.json`` where they are recorded."""
    from robustlab.agents.classical.margins import policy_margins

    rows = []
    for agent, seeds in models.items():
        for seed, rel in seeds.items():
            path = run_dir / rel / "policy.json"
            if not path.exists():
                continue
            # recomputed from the saved design: a cached LQR/LQG reads as a new one
            margins = policy_margins(json.loads(path.read_text())) or {}
            if not margins:
                continue
            row = {"agent": agent, "train_seed": int(seed)}
            row.update({k: margins.get(k) for k in MARGIN_KEYS})
            rows.append(row)
    frame = pd.DataFrame(rows, columns=["agent", "train_seed", *MARGIN_KEYS])
    return frame.astype({k: "float64" for k in MARGIN_KEYS})


def read_trained_steps(
    run_dir: Path, models: dict[str, dict[str, str]]
) -> dict[tuple[str, int], int]:
    """(agent, seed) -> ``training.train_steps`` of ``models/<agent>/seed_<s>/policy.json``.

    The learning curve's last point is the last *finished* episode, which can fall short of the
    steps trained (a PPO rollout ends mid-episode); training's own record is exact."""
    out = {}
    for agent, seeds in models.items():
        for seed, rel in seeds.items():
            path = run_dir / rel / "policy.json"
            try:
                steps = json.loads(path.read_text()).get("training", {}).get("train_steps")
            except (OSError, ValueError, AttributeError):
                continue
            if isinstance(steps, int) and not isinstance(steps, bool):
                out[(str(agent), int(seed))] = steps
    return out


def read_run(run_dir: str | Path) -> RunData:
    """Load ``manifest.json``, ``episodes.parquet``, ``curves.parquet``, the margins and
    ``searches.parquet`` where a study ran searches."""
    run_dir = Path(run_dir)
    manifest_path = run_dir / "manifest.json"
    if not manifest_path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run folder: no manifest.json in it")
    manifest = json.loads(manifest_path.read_text())
    episodes = _read_table(run_dir / "episodes.parquet", EPISODE_COLUMNS, "episodes.parquet")
    if episodes.empty:
        raise ValueError(f"{run_dir / 'episodes.parquet'} holds no evaluation episodes")
    curves = _read_table(run_dir / "curves.parquet", CURVE_COLUMNS, "curves.parquet")
    margins = read_margins(run_dir, manifest.get("models") or {})
    searches = pd.DataFrame()
    if (run_dir / "searches.parquet").exists():
        searches = _read_table(
            run_dir / "searches.parquet", SEARCH_RESULT_COLUMNS, "searches.parquet"
        )
    trained = read_trained_steps(run_dir, manifest.get("models") or {})
    return RunData(run_dir, manifest, episodes, curves, margins, searches, trained)
