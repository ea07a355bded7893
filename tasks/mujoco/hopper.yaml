# Task card. Every field is described in docs/tasks.md.
name: mujoco/hopper
domain: mujoco
env_id: Hopper-v5
env_kwargs: {}
modality: state
observation:
  state_dim: 11
  entries: ['pos:rootz', 'pos:rooty', 'pos:thigh_joint', 'pos:leg_joint', 'pos:foot_joint', 'vel:rootx',
    'vel:rootz', 'vel:rooty', 'vel:thigh_joint', 'vel:leg_joint', 'vel:foot_joint']
action_space:
  type: continuous
  dim: 3
  low: -1.0
  high: 1.0
return_scale: 1000.0
max_episode_steps: 1000
max_timestep: 1000
evaluation:
  episodes: 10
  target_returns: [3600, 1800]
  seed_base: 100000
references:
  random: -20.272305
  expert: 3234.3
  measured_random: 13.3
  source: 'random and expert: D4RL REF_MIN_SCORE / REF_MAX_SCORE (Fu et al. 2020), measured on the v2
    environment and kept for comparability with published D4RL-normalised scores; v5 dynamics are close to
    v2 but not identical. measured_random: uniform random policy on this v5 card, 100 episodes through the
    harness (generalist evaluate --policy random --episodes 100, seeds 100000..100099)'
