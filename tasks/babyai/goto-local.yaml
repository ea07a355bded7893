# Task card. Every field is described in docs/tasks.md.
name: babyai/goto-local
domain: babyai
env_id: BabyAI-GoToLocal-v0
env_kwargs: {}
modality: grid
observation:
  image_shape: [7, 7, 3]
action_space:
  type: discrete
  n: 7
return_scale: 1.0
max_episode_steps: 64
max_timestep: 64
evaluation:
  episodes: 100
  target_returns: [1.0]
  seed_base: 100000
references:
  random: 0.1376
  expert: 1.0
  source: 'random: a uniform random policy''s mean return through the evaluation harness, the JAT convention
    (1000 episodes, seeds 100000..100999, success rate 0.236; generalist evaluate
    --policy random --tasks babyai/goto-local --episodes 1000). expert: 1, the bound on any return, as BabyAI''s success
    reward is 1 - 0.9 * steps / max_steps (Chevalier-Boisvert et al. 2019)'
