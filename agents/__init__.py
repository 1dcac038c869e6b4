"""Optional RL agents (the ``rl`` extra: stable-baselines3 + torch).

Learned excitation for the online inertial-parameter estimator, on ``FreeFlyerExcitation-v0``
(:mod:`freeflyer_env.envs.excitation`):

* :mod:`agents.train` — PPO training (``python -m agents.train`` / ``freeflyer-train-excitation``);
* :mod:`agents.evaluate` — comparison with non-learned baselines on held-out robots, per preset
  with bootstrap intervals (``freeflyer-evaluate-excitation``, docs/sweeps.md#the-per-preset-table);
* :mod:`agents.residual` — the residual policy on top of the information-optimal multisine
  (``python -m agents.residual``, docs/sweeps.md#residual-excitation);
* :mod:`agents.barrier` — the box barrier, a safety filter zero in the box's interior
  (docs/sweeps.md#the-box-barrier);
* :mod:`agents.sweep` — Ray Tune sweeps of seeds × hyper-parameters × reward variants
  (``freeflyer-sweep-excitation``, the ``sweep`` extra, docs/sweeps.md#sweeps);
* :mod:`agents.baselines` — zero wrench, random multisine, the seed paper's sinusoids and the
  information-optimal (D-optimal) multisine;
* ``agents/policies/paired_tempo_excitation.zip`` — the shipped policy, one decision per episode:
  the gains and the tempo of the information-optimal multisine, from the robot's nominal
  features, bounded by the saturation margin, through the box barrier
  (docs/sweeps.md#the-tempo-policy), trained in common-noise groups
  (docs/sweeps.md#common-noise-groups); ``agents/policies/tempo_excitation.zip`` — the previous
  one, the same policy trained without the groups;
  ``agents/policies/residual_margin_excitation.zip`` — the one before, a residual on the
  design at twice its amplitudes (docs/sweeps.md#the-shipped-residual-policy);
  ``agents/policies/gain_excitation.zip`` — a gain policy with action repeat
  (docs/sweeps.md#the-gain-policy-with-action-repeat);
  ``agents/policies/residual_info_excitation.zip`` — the previous one, on the design itself with
  no margin (docs/sweeps.md#the-information-reward-policy);
  ``agents/policies/residual_barrier_excitation.zip`` — the one before, without the information reward;
  ``agents/policies/residual_excitation.zip`` — the earlier residual policy with a fixed hold;
  ``agents/policies/ppo_excitation.zip`` — the earlier full-authority policy (see ``agents/README.md``).

Importing :mod:`agents` itself imports neither torch, stable-baselines3 nor ray.
"""
