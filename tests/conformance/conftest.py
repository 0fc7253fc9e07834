"""Every conformance test runs on both paths of the physics: compiled, and the same source
uncompiled (``robustlab.envs.compiled.use_compiled``)."""

from __future__ import annotations

import pytest

from robustlab.envs import compiled


@pytest.fixture(autouse=True, params=["compiled", "uncompiled"])
def physics_path(request):
    """Run the test with the envs on the compiled path, then on the uncompiled one."""
    before = compiled.is_compiled()
    compiled.use_compiled(request.param == "compiled")
    yield request.param
    compiled.use_compiled(before)
