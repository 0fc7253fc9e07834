"""``robustlab list``: every section prints, external-policy agents and plug-ins included."""

from __future__ import annotations

from robustlab.cli import main


def test_list_agents_names_the_external_policies(capsys):
    assert main(["list", "agents"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "agents:"
    sb3 = "  sb3        a Stable-Baselines3 (or sb3-contrib) model saved elsewhere: path, class"
    assert sb3 in out
    assert "  policy     your own policy, built by entry = 'package.module:make_policy'" in out
    assert not any("plug-in from" in line for line in out), "no plug-in is installed here"


def test_list_environments_shows_the_hardware_twin(capsys):
    assert main(["list", "environments"]) == 0
    out = capsys.readouterr().out.splitlines()
    twin = [line.split()[0] for line in out if "hardware twin" in line]
    assert twin == ["robustlab/LabCartPoleTwin-v0", "robustlab/LabCartPoleTwinReal-v0"]
    assert any(line.split()[0] == "robustlab/LabCartPoleTwinSim-v0" for line in out[1:])
    assert "motor voltage ±8 V (hardware twin, real preset)" in out[-1]


def test_list_perturbations_shows_robustlabs_own_without_a_package(capsys):
    assert main(["list", "perturbations"]) == 0
    out = capsys.readouterr().out
    assert "  sensor_noise   [sensor] additive Gaussian noise on the observation\n" in out
