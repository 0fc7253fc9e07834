"""What ``robustlab list`` prints: environments, perturbations and profiles, agents, studies.

Perturbations and agents that installed packages add through entry points (plug-ins,
:mod:`robustlab.plugins`) are listed with the package they come from; one that fails to load is
listed with the reason, so that one broken package does not hide the others.
"""

from __future__ import annotations

from pathlib import Path


def _environments() -> list[str]:
    from robustlab.envs import ENV_IDS

    lines = []
    for env_id, kwargs in ENV_IDS.items():
        mode = kwargs["action_mode"]
        action = "Box [-1, 1]" if mode == "continuous" else "Discrete(2)"
        lines.append(f"  {env_id:36s} {action}, force_max {kwargs['force_max']:g} N")
    from robustlab.envs import TWIN_IDS, TwinParams

    volts = TwinParams().voltage_max
    for env_id, kwargs in TWIN_IDS.items():
        preset = kwargs.get("preset", "ideal")
        lines.append(
            f"  {env_id:36s} Box [-1, 1], motor voltage ±{volts:g} V (hardware twin, "
            f"{preset} preset)"
        )
    return lines


def _perturbations() -> list[str]:
    from robustlab.wrappers import describe_perturbations

    lines = []
    for entry in describe_perturbations():
        origin = f" ({entry['package']})" if entry.get("package") else ""
        lines.append(f"  {entry['name']:14s} [{entry['family']}] {entry['summary']}{origin}")
        for argument in entry["arguments"]:
            default = argument.get("default")
            doc = argument.get("doc", "")
            lines.append(
                f"      {argument['name']} ({argument.get('type', '')}, default {default!r}): {doc}"
            )
    return lines


def _profiles() -> list[str]:
    from robustlab.wrappers import list_profiles, load_profile

    lines = []
    for name in list_profiles():
        profile = load_profile(name)
        names = ", ".join(name for name, _ in profile.perturbations)
        lines.append(f"  {profile.name:14s} {profile.description} [{names}]")
    return lines


def _agents() -> list[str]:
    from robustlab.agents import ALGORITHMS
    from robustlab.plugins import PluginError

    lines = []
    for name in sorted(ALGORITHMS):
        origin = ALGORITHMS.origin(name)
        try:
            text = ALGORITHMS[name].description
        except PluginError as error:
            text = f"(failed to load: {error})"
        lines.append(f"  {name:10s} {text}" + (f" ({origin.describe()})" if origin else ""))
    return lines


def _studies(studies_dir: Path) -> list[str]:
    import tomllib

    lines = []
    for path in sorted(studies_dir.glob("*.toml")):
        try:
            description = tomllib.loads(path.read_text()).get("description", "")
        except (OSError, tomllib.TOMLDecodeError) as error:
            description = f"(unreadable: {error})"
        lines.append(f"  {path!s:36s} {description}")
    return lines or [f"  (no studies in {studies_dir}/)"]


def print_listing(what: str | None, studies_dir: Path) -> None:
    """Print one section, or all of them."""
    sections = {
        "environments": _environments,
        "perturbations": _perturbations,
        "profiles": _profiles,
        "agents": _agents,
        "studies": lambda: _studies(studies_dir),
    }
    for name, lines in sections.items():
        if what not in (None, name):
            continue
        print(f"{name}:")
        for line in lines():
            print(line)
