name: mujoco-pdit-probe
description: >
  Why single-task `pdit` scores below `dt` on MuJoCo `medium` data at 1000 steps (docs/generalist.md):
  Hopper alone, the generalist recipe's settings, one change at a time from the first row
  (state entries per perceiving token, learning rate, dropout, context length, steps); then the
  best tokenization on the other two bodies. The harness, 20 episodes on the cards' seeds, first
  target, greedy, last checkpoint.
recipe: generalist
overrides: ["mixture={mujoco/hopper: 1.0}", training.steps=1000]
data:
  - {task: mujoco/hopper, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/halfcheetah, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium-replay, steps: 180000, train_steps: 300000, eval_every: 2000, seed: 0}
evaluation:
  tasks: [mujoco/hopper, mujoco/halfcheetah, mujoco/walker2d]
  episodes: 20
table: {kind: scores}
runs:
  pdit: {overrides: [], seeds: [0, 1]}
  dt: {overrides: [model.variant=dt], seeds: [0, 1]}
  pdit-entries4: {overrides: [tokenizer.entries_per_patch=4], seeds: [0]}
  pdit-entries11: {overrides: [tokenizer.entries_per_patch=11], seeds: [0, 1]}
  pdit-lr3e-4: {overrides: [optimizer.lr=3e-4], seeds: [0]}
  pdit-dropout0: {overrides: [model.dropout=0.0], seeds: [0]}
  pdit-k20: {overrides: [model.context_length=20], seeds: [0]}
  pdit-3000-steps: {overrides: [training.steps=3000], seeds: [0]}
  dt-3000-steps: {overrides: [model.variant=dt, training.steps=3000], seeds: [0]}
  # the whole state as one perceiving token, on every body (17 entries: the largest state)
  pdit-entries17: {overrides: [tokenizer.entries_per_patch=17], seeds: [0, 1]}
  pdit-entries17-halfcheetah: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", tokenizer.entries_per_patch=17], seeds: [0]}
  pdit-entries17-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", tokenizer.entries_per_patch=17], seeds: [0]}
  pdit-entries17-walker2d-medium-replay: {overrides: ["mixture={mujoco/walker2d: 1.0}", datasets.mujoco/walker2d=medium-replay, tokenizer.entries_per_patch=17], seeds: [0]}
  # why HalfCheetah fails in the generalist: two bodies in one network, 1,000 steps each (per-entry
  # tokens, as the generalist), with the body of the same token layout (Walker2d) or another (Hopper)
  pdit-halfcheetah-walker2d: {overrides: ["mixture={mujoco/halfcheetah: 1.0, mujoco/walker2d: 1.0}", training.steps=2000], seeds: [0]}
  pdit-halfcheetah-hopper: {overrides: ["mixture={mujoco/halfcheetah: 1.0, mujoco/hopper: 1.0}", training.steps=2000], seeds: [0]}
