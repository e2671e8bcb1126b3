"""JAX-native urban driving envs (the paper's UnprotectedLeftTurn and Merge); see docs/driving.md.

``make_driving_env(scenario, **overrides)`` gives a functional env with pure, jittable ``reset`` /
``step``, their batch-last forms ``reset_batch`` / ``step_batch`` and the auto-resetting
``autoreset_step`` / ``autoreset_step_batch``. Rendering: ``scn.envs.driving.render``.
"""

from scn.envs.driving.scenarios import (
    SCENARIOS,
    DrivingConfig,
    DrivingEnv,
    DrivingState,
    LeftTurnConfig,
    MergeConfig,
    make_config,
    make_driving_env,
    take_env,
)

__all__ = ["SCENARIOS", "DrivingConfig", "DrivingEnv", "DrivingState", "LeftTurnConfig",
           "MergeConfig", "make_config", "make_driving_env", "take_env"]
