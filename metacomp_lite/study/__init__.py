"""The study: this reproduction's grid of trainings and evaluations, built on :mod:`metacomp_lite.method`.

- :mod:`.profiles` (smoke / quick / full / paper), :mod:`.run_specs` (a run's or a cell's specification, the
  datasets' places), :mod:`.scheduler` (trains and evaluates the grid, resumably), :mod:`.result_store` (the tidy
  table of every evaluation)
- references and checks: :mod:`.reference_fills` (nearest and classical fills), :mod:`.learning_curves`,
  :mod:`.inner_step_diagnostic`, :mod:`.pose_check`

It imports nothing from :mod:`metacomp_lite.reporting` (tests/test_layers.py).
"""
