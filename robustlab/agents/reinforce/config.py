"""The REINFORCE agent's hyper-parameters: one frozen, TOML-expressible config per agent.

Defaults are the lab's (see :mod:`robustlab.agents.reinforce.train` for where each one comes
from): a 4→64→1 ReLU network with N(0, 1) weights, Adam at 5e-3, γ = 0.98, one update per
episode, a Gaussian policy with fixed variance σ² = 5 and the log-probability of the unclipped
sample.

Example:
    >>> cfg = ReinforceConfig.model_validate({"baseline": {"kind": "constant", "value": 20}})
    >>> cfg.baseline.value, cfg.sigma2, cfg.gamma
    (20.0, 5.0, 0.98)
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from robustlab.agents.competence import StopAtConfig
from robustlab.config import StrictConfig

PolicyKind = Literal["gaussian_fixed", "gaussian_learned", "softmax"]


class NoBaseline(StrictConfig):
    """Advantage = the (possibly standardised) discounted return G_t."""

    kind: Literal["none"] = "none"
    """Selects this baseline."""


class ConstantBaseline(StrictConfig):
    """Advantage = G_t − b for a fixed b (the lab compared b = 20, 50, 250)."""

    kind: Literal["constant"] = "constant"
    """Selects this baseline."""
    value: float
    """b, in return units (reward × steps, discounted)."""


class AverageBaseline(StrictConfig):
    """Advantage = G_t − b_k, b_k a running average over the agent's previous episodes.

    What is averaged is each episode's mean discounted return ``mean_t G_t`` (the quantity the
    baseline is subtracted from). The current episode is not included, so the estimator stays
    unbiased. b is ``initial`` before the first episode.
    """

    kind: Literal["average"] = "average"
    """Selects this baseline."""
    rate: float | None = Field(default=None, gt=0.0, le=1.0)
    """Exponential-average rate per episode; None for the plain mean of all previous episodes."""
    initial: float = 0.0
    """b before any episode has been seen, in return units."""


class ValueBaseline(StrictConfig):
    """Advantage = G_t − V(s_t), V a learned state-value critic fitted to G_t by least squares.

    The critic is its own network (same activation and initialisation rule as the policy) with
    its own Adam; it is updated once per episode, on the same episode, after the advantages have
    been computed with its previous parameters.
    """

    kind: Literal["value"] = "value"
    """Selects this baseline."""
    hidden_sizes: tuple[int, ...] = (64,)
    """Hidden layer widths of the critic."""
    lr: float = Field(default=5e-3, gt=0.0)
    """Adam learning rate of the critic."""


Baseline = Annotated[
    NoBaseline | ConstantBaseline | AverageBaseline | ValueBaseline, Field(discriminator="kind")
]


class ReinforceConfig(StrictConfig):
    """Hyper-parameters of one REINFORCE agent (Monte-Carlo policy gradient, one update/episode).

    Environment choices are not here: the lab's 1 N force limit is the env id
    ``robustlab/CartPoleLab-v0`` (actions clipped to [-1, 1] and applied as that many newtons),
    chosen by whoever trains the agent.
    """

    policy: PolicyKind = "gaussian_fixed"
    """``gaussian_fixed`` (variance ``sigma2``), ``gaussian_learned`` (state-independent log-std
    parameter, initialised at √sigma2) or ``softmax`` (categorical, for Discrete actions)."""
    sigma2: float = Field(default=5.0, gt=0.0)
    """Gaussian variance σ² in action units² (the lab: 5, i.e. σ ≈ 2.24 on a [-1, 1] action)."""
    hidden_sizes: tuple[int, ...] = (64,)
    """Hidden layer widths of the policy network (the lab: one layer of 64)."""
    activation: Literal["relu", "tanh"] = "relu"
    """Hidden activation (the lab: ReLU)."""
    init: Literal["normal", "torch"] = "normal"
    """Weight initialisation: ``normal`` = weights N(0, 1), biases 0 (the lab's ``init_weights``);
    ``torch`` = PyTorch's ``nn.Linear`` default (Kaiming-uniform)."""
    lr: float = Field(default=5e-3, gt=0.0)
    """Learning rate of the policy's optimiser."""
    optimizer: Literal["adam", "rmsprop"] = "adam"
    """The policy's optimiser, at ``lr``: ``adam`` (the lab's template; ``torch.optim.Adam``'s
    defaults) or ``rmsprop`` (the earliest copies of the template; ``torch.optim.RMSprop``'s
    defaults: α = 0.99, ε = 1e-8, no momentum, not centred)."""
    gamma: float = Field(default=0.98, ge=0.0, le=1.0)
    """Discount factor γ of the returns-to-go G_t = Σ_k γ^(k−t) r_k."""
    episodes: int = Field(default=5000, ge=1)
    """Training episodes, one policy update after each (the cap when ``stop_at`` is set)."""
    baseline: Baseline = NoBaseline()
    """What is subtracted from G_t: ``{kind = "none" | "constant" | "average" | "value"}``."""
    standardize: bool = False
    """Standardise the episode's returns-to-go to zero mean, unit variance before the baseline."""
    loss_reduction: Literal["mean", "sum"] = "mean"
    """Loss over the episode's steps: mean (the lab's template) or sum of −log π(a_t|s_t)·A_t."""
    log_prob: Literal["unclipped", "clipped"] = "unclipped"
    """Gaussian log-likelihood of the raw sample the env then clips (``unclipped``, the lab), or
    of the applied, clipped action under the censored Gaussian (``clipped``: tail mass at the
    bounds)."""
    max_grad_norm: float | None = Field(default=None, gt=0.0)
    """Clip this agent's policy gradient to this global L2 norm; None (the lab) for no clipping."""
    evaluate_deterministic: bool = True
    """Test with the mean action (the lab's protocol) or with sampled actions."""
    stop_at: StopAtConfig | None = None
    """Stop training once the mean-action policy succeeds on this share of nominal check
    episodes, checked after the episode in which the agent's env steps pass a multiple of
    ``every_steps`` (:mod:`robustlab.agents.competence`); None trains all ``episodes``."""

    @model_validator(mode="before")
    @classmethod
    def _baseline_shorthand(cls, data: Any) -> Any:
        # `baseline = "none"` in TOML is accepted for `{kind = "none"}`.
        if isinstance(data, dict) and isinstance(data.get("baseline"), str):
            data = {**data, "baseline": {"kind": data["baseline"]}}
        return data

    def saved_fields(self) -> dict[str, Any]:
        """The config as saved in ``policy.json``: JSON, without ``stop_at`` when it is unset,
        so that an agent trained without it is saved as before ``stop_at`` existed."""
        return self.model_dump(mode="json", exclude=None if self.stop_at else {"stop_at"})

    @property
    def is_gaussian(self) -> bool:
        """True for the two Gaussian policies (Box actions)."""
        return self.policy != "softmax"
