"""The cart-pole env tests run on both paths of the physics: compiled, and the same source
uncompiled (``robustlab.envs.compiled.use_compiled``)."""

from __future__ import annotations

import pytest

from robustlab.envs import compiled

BOTH_PATHS = {"test_cartpole", "test_dynamics", "test_vector"}
"""The modules whose tests run twice (the others test envs of their own, or both paths at once)."""


def pytest_generate_tests(metafunc):
    if metafunc.module.__name__.rsplit(".", 1)[-1] in BOTH_PATHS:
        metafunc.parametrize("physics_path", ["compiled", "uncompiled"], indirect=True)


@pytest.fixture(autouse=True)
def physics_path(request):
    """The envs on the compiled path, or on the uncompiled one where the test is so marked."""
    before = compiled.is_compiled()
    compiled.use_compiled(getattr(request, "param", "compiled") == "compiled")
    yield getattr(request, "param", "compiled")
    compiled.use_compiled(before)
