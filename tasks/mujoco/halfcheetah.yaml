# Task card. Every field is described in docs/tasks.md.
name: mujoco/halfcheetah
domain: mujoco
env_id: HalfCheetah-v5
env_kwargs: {}
modality: state
observation:
  state_dim: 17
  entries: ['pos:rootz', 'pos:rooty', 'pos:bthigh', 'pos:bshin', 'pos:bfoot', 'pos:fthigh', 'pos:fshin',
    'pos:ffoot', 'vel:rootx', 'vel:rootz', 'vel:rooty', 'vel:bthigh', 'vel:bshin', 'vel:bfoot', 'vel:fthigh',
    'vel:fshin', 'vel:ffoot']
action_space:
  type: continuous
  dim: 6
  low: -1.0
  high: 1.0
return_scale: 1000.0
max_episode_steps: 1000
max_timestep: 1000
evaluation:
  episodes: 10
  target_returns: [12000, 6000]
  seed_base: 100000
references:
  random: -280.178953
  expert: 12135.0
  measured_random: -275.7
  source: 'random and expert: D4RL REF_MIN_SCORE / REF_MAX_SCORE (Fu et al. 2020), measured on the v2
    environment and kept for comparability with published D4RL-normalised scores; v5 dynamics are close to
    v2 but not identical. measured_random: uniform random policy on this v5 card, 100 episodes through the
    harness (generalist evaluate --policy random --episodes 100, seeds 100000..100099)'
