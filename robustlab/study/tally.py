"""A rollout's sums per slot (return, length, squared effort and state), one compiled pass a step.

:func:`robustlab.study.evaluate.rollout` adds each step of the slots still in their first
episode to these sums. numpy needed about a dozen passes over the batch and as many temporaries
a step for them (a masked add, a square and a select per sum). At 5000 slots that was about as
long as the perturbed env's own step. One compiled pass gives the same sums, bit for bit.
"""

from __future__ import annotations

from robustlab.envs import compiled


@compiled.compiled
def add_step(active, rewards, force, state, returns, lengths, effort_sq, state_sq):
    """Add one step to the sums of the slots where ``active`` (bool, ``(N,)``) is set.

    ``returns`` (float64) gains ``rewards``, ``lengths`` (int64, steps) one, ``effort_sq``
    the square of ``force`` (float64, in the env's force unit, N for the cart-pole) and
    ``state_sq`` ``(N, D)`` the squares of ``state`` ``(N, D)``, each squared in the state's
    own dtype as numpy's ``np.square`` does. A ``state`` of no rows (an env without one) adds
    nothing to ``state_sq``."""
    n = active.shape[0]
    # A finished slot adds an exact 0, as numpy's select did: a select, not a branch, so that
    # LLVM vectorises the loops. The state's loop runs along the slots: the cart-pole's state
    # is a view of its (D, N) rows, and the rollout's state_sq one of a (D, N) array.
    for i in range(n):
        live = active[i]
        returns[i] += rewards[i] if live else 0.0
        lengths[i] += live
        f = force[i]
        effort_sq[i] += f * f if live else 0.0
    if state.shape[0] == n:
        for d in range(state.shape[1]):
            for i in range(n):
                s = state[i, d]
                state_sq[i, d] += s * s if active[i] else 0.0


PLAIN, COMPILED, kernels = compiled.module_kernels(globals(), compiled)
