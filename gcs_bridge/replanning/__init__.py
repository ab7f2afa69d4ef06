"""Algorithm 2 live: replan every step in a worker process, adopt a better plan that fits."""

from gcs_bridge.replanning.loop import LiveLoop
from gcs_bridge.replanning.step import StepRequest, StepResult, plan_step, planning_reserve, warm_up

__all__ = ["LiveLoop", "StepRequest", "StepResult", "plan_step", "planning_reserve", "warm_up"]
