"""The Gymnasium environments (thin stateful shells over ``freeflyer_env``'s pure functions)."""

from freeflyer_env.envs.docking import FreeFlyerDockingEnv
from freeflyer_env.envs.excitation import FreeFlyerExcitationEnv
from freeflyer_env.envs.freeflyer import FreeFlyerEnv

__all__ = ["FreeFlyerDockingEnv", "FreeFlyerEnv", "FreeFlyerExcitationEnv"]
