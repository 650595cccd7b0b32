"""Integrations with the tools users train in (import each one explicitly: they import
their third-party library at import).

* :mod:`robustcheck.integrations.sb3`: ``RobustnessEvalCallback``, attacked evaluations
  during stable-baselines3 training.
"""
