# One PDiT over all three domains at a size this 2-core CPU trains in about an hour and a half
# (issue 12): the `generalist` mixture (six BabyAI levels, three MuJoCo bodies, Pong and
# Breakout), one task per micro-batch, per-task heads. Settings are the BabyAI CPU recipe's
# (babyai-paper-cpu, chosen by measurement in docs/babyai.md): the `small` preset, K = 8, the grid
# as channel planes, lr 1e-3. 11,000 steps are 1,000 per task on average; a single-task model
# trained 1,000 steps is its reference (tasks/studies/generalist.yaml). Measured step cost here
# (one thread, batch 64, bf16): about 0.25 s on BabyAI, 0.2 s on MuJoCo, 0.85 s on Atari batches.
# `generalist-paper` holds the GPU size.
# pretrained/generalist-small-33000-steps is this recipe with `--set tokenizer.entries_per_patch=17`
# (each MuJoCo state one perceiving token; docs/generalist.md) and 33,000 steps, kept an override
# so the study's per-entry runs stay what they were; the release, pretrained/generalist-small, is
# the average of its weights with those of a 3,000-step fine-tune of it (`generalist merge`).
mixture: generalist
datasets:
  default: expert
  mujoco: medium
tokenizer:
  grid_mode: plane
model:
  preset: small
  context_length: 8
optimizer:
  lr: 1.0e-3
  warmup_steps: 200
training:
  steps: 11000
  batch_size: 64
  threads: 1
logging:
  every: 25
  tracker: null
checkpoint:
  every: 500
evaluation:
  every: 0
  episodes: 0
output_dir: runs/generalist
