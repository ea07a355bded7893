# The README's main job: one tiny PDiT over one task per domain, minutes on a 2-core CPU.
# Data: `generalist quickstart` collects it first (BabyAI bot demonstrations; random-policy
# MuJoCo and Atari episodes, since behaviour policies take hours to train here).
# BabyAI weighs double: the random-policy data of the other two tasks has nothing to imitate.
mixture:
  babyai/goto-redball: 2.0
  mujoco/hopper: 1.0
  atari/pong: 1.0
datasets:
  default: random
  babyai/goto-redball: expert
model:
  preset: tiny
  context_length: 8
optimizer:
  lr: 1.0e-3
  warmup_steps: 20
training:
  steps: 1000
  batch_size: 32
  # A tiny model's ops are too small to split across threads: with anything else running on the
  # 2 cores, 2 threads measured 6.6x slower per step than 1 (954 vs 145 ms, batch 32, K=8).
  threads: 1
  # fp32, not the bf16 default: a tiny model's products are too small for the bf16 units to pay
  # (measured equal: 0.093 vs 0.086 s per Hopper step, 0.290 vs 0.300 s per BabyAI step, one run
  # of `generalist benchmark training --presets tiny`), and the README's table is fp32's.
  mixed_precision: fp32
logging:
  every: 20
checkpoint:
  every: 250
  keep_last: 2
evaluation:
  episodes: 8
  num_envs: 4
  max_steps: 200
output_dir: runs/quickstart
