"""Jenga Lab's science: the MuJoCo tower, the primitives, concepts, the Bayesian neural network,
inference, the MPC, the game, the baselines, the learning curve and the perception of robot
sessions (Fazeli et al., "See, feel, act", Science Robotics 2019)."""

SCIENCE_VERSION = 1
"""The version of what decides a result: the simulation, the primitives, the game, the models and
the controllers. A change that alters their samples bumps it (``jenga science`` prints the
digest that ``tests/jenga_core/test_science.py`` holds it to), so that results computed by
different science, such as the learning curve's cells, are never mixed."""
