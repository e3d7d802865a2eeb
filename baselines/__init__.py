"""Classical baselines for coop-envs: the thesis's cascade controller as a policy."""

from coop_envs.baselines.cascade import CascadeController, CascadePolicy
from coop_envs.baselines.config import CascadeConfig, load_controller_config

__all__ = ["CascadeConfig", "CascadeController", "CascadePolicy", "load_controller_config"]
