"""``robustlab identify``: on an env id, on a plant server, and with bad arguments."""

from __future__ import annotations

import gymnasium as gym

from robustlab.cli import main
from robustlab.plant import PlantServer
from robustlab.sysid import load_identified


def test_identify_writes_the_model_of_an_env_id(tmp_path, capsys):
    out = tmp_path / "model.toml"
    rc = main(
        ["identify", "robustlab/ContinuousCartPole-v1", "--env-arg", "cart_mass=1.3",
         "--episodes", "2", "--out", str(out)]
    )  # fmt: skip
    assert rc == 0
    assert "cart_mass" in capsys.readouterr().out
    assert abs(load_identified(out).params.cart_mass - 1.3) < 1e-3


def test_identify_drives_a_plant_over_the_socket(tmp_path):
    server = PlantServer(lambda: gym.make("robustlab/ContinuousCartPole-v1", cart_mass=1.3))
    server.start()
    try:
        out = tmp_path / "rig.json"
        host, port = server.address
        rc = main(
            ["identify", "--plant", f"{host}:{port}", "--model", "robustlab/ContinuousCartPole-v1",
             "--episodes", "1", "--out", str(out), "--fields", "cart_mass"]
        )  # fmt: skip
    finally:
        server.shutdown()
    assert rc == 0
    result = load_identified(out)
    assert abs(result.params.cart_mass - 1.3) < 1e-3 and result.source["env"] == "RemotePlantEnv"


def test_bad_arguments_exit_2_with_one_line(capsys):
    assert main(["identify", "--env-arg", "preset"]) == 2
    assert "--env-arg: expected KEY=VALUE, got 'preset'" in capsys.readouterr().err
    assert main(["identify", "robustlab/NoSuchEnv-v0"]) == 2
