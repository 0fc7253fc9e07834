"""Policies trained elsewhere, swept like robustlab's own: an SB3 ``.zip`` or a user's Python entry.

``algo = "sb3"`` loads a model that Stable-Baselines3 (or sb3-contrib) saved; ``algo = "policy"``
calls ``package.module:make_policy`` for an object with robustlab's ``Policy`` protocol or a plain
``act(observations) -> actions`` callable. Neither is trained: its "training" copies the file into
the model cache (an SB3 zip) or records the entry, so evaluation, pairing and reports treat it like
any trained agent. Each is one design (``deterministic_in_seed``): the seed changes nothing.
Importing this package loads neither SB3 nor user code.
"""
