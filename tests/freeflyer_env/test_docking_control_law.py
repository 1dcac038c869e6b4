"""The docking runs' control laws (docs/control.md#the-benchmarks-laws): every controller of an
episode gets the named law's gains, chosen from the env's pose noise and control interval."""

from __future__ import annotations

import math

import pytest

from adaptive.control import CONTROL_LAWS, TrackingGains
from freeflyer_env.docking_runs import control_law_gains, make_docking_agent, plan_for_observation
from freeflyer_env.envs.docking import FreeFlyerDockingEnv

NOISY = {"position_noise_std": 1e-3, "attitude_noise_std": math.radians(0.1)}


def test_each_law_gives_every_controller_the_same_gains():
    for options in (NOISY, {}):
        env = FreeFlyerDockingEnv(**options)
        obs, _ = env.reset(seed=3)
        plan = plan_for_observation(env, obs)
        for law in CONTROL_LAWS:
            gains = {
                c: make_docking_agent(env, plan, c, control_law=law).controller.gains
                for c in ("oracle", "nominal", "adaptive-dqvi4")
            }
            assert len(set(gains.values())) == 1
            assert gains["oracle"] == control_law_gains(env, law)
            assert (
                make_docking_agent(env, plan, "oracle", control_law=law).controller.control_dt
                == env.control_dt
            )
    env = FreeFlyerDockingEnv(**NOISY)
    assert control_law_gains(env, "pd") == TrackingGains()
    robust = control_law_gains(env, "robust")
    # 1 mm, 0.1°, Δt = 0.05 s: position at the sampled loop's cap, attitude at the inertia bound
    assert robust.natural_frequency_position == pytest.approx(2.0)
    assert robust.natural_frequency_attitude == pytest.approx(1.0)
    assert control_law_gains(env, "robust-pid").has_integral
    slow = FreeFlyerDockingEnv(control_dt=0.1, **NOISY)
    assert control_law_gains(slow, "robust").natural_frequency_position == pytest.approx(1.0)
    with pytest.raises(ValueError, match="control_law"):
        control_law_gains(env, "lqr")


def test_the_contact_switch_gives_partial_adoption_to_dqvi4_only():
    """With declared changes the DQVI4 agent adopts mass and CoM in part; the FD agent does not, as
    without the switch: FD fits on noisy measured twists are biased with small standard errors,
    and adopting their mass and CoM flew 47 of 50 noisy episodes into the port."""
    env = FreeFlyerDockingEnv()
    obs, _ = env.reset(seed=0)
    plan = plan_for_observation(env, obs)
    for controller, partial in (("adaptive-dqvi4", True), ("adaptive-fd", False)):
        agent = make_docking_agent(env, plan, controller, declared_changes_only=True)
        assert agent.partial_adoption is partial
        assert make_docking_agent(env, plan, controller).partial_adoption is partial
