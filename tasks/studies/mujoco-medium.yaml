name: mujoco-medium
description: >
  Goal 3's `medium` half, asked with the protocol that decided `medium-replay`
  (`mujoco-medium-replay`): `mujoco-pdit-dt` left `medium` at two seeds and 20 episodes a row
  (`pdit` level with `dt` within about 1.5 points on HalfCheetah and Walker2d, Hopper
  inseparable). The same rows (the generalist recipe cut to one body, the whole state as one
  token, 1,000 steps) on each body's `medium` data, 200,000 steps of the shipped SAC policy,
  100 episodes a seed: `dt`, the paper's `pdit`, and `pdit` with the observation shortcut (beyond
  the paper), the one model `mujoco-medium-replay` decided above `dt` on all three bodies. The
  plan, written before any run: seeds 0-9 of every row first; the criterion for each body is
  `generalist compare --model <pdit or shortcut seeds> --reference <dt seeds> --threshold 1`,
  unpaired, as the goal reads ("at least DT's score"), with `--paired` beside it; where a
  variant is undecided on a body, seeds 10-39 of it and of `dt` run there and it is read again at
  forty. On `medium` a level model can stay undecided at threshold 1 at any count of seeds
  (HalfCheetah's `medium` data capped every variant near 35), so a read at threshold 0.95 (no
  more than 5% below `dt`) is reported beside the criterion, labelled as not the goal. Precision
  `auto`; each result's `training.mixed_precision` says which. The harness: the card's seeds,
  first target, greedy, last checkpoint.
recipe: generalist
overrides: [tokenizer.entries_per_patch=17, training.steps=1000]
data:
  - {task: mujoco/hopper, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/halfcheetah, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium, steps: 200000, seed: 0}
evaluation:
  tasks: [mujoco/hopper, mujoco/halfcheetah, mujoco/walker2d]
  episodes: 100
table: {kind: scores}
runs:
  dt-hopper-medium: {overrides: ["mixture={mujoco/hopper: 1.0}", model.variant=dt], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  pdit-hopper-medium: {overrides: ["mixture={mujoco/hopper: 1.0}"], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  pdit-shortcut-hopper-medium: {overrides: ["mixture={mujoco/hopper: 1.0}", model.observation_shortcut=true], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  dt-halfcheetah-medium: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", model.variant=dt], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  pdit-halfcheetah-medium: {overrides: ["mixture={mujoco/halfcheetah: 1.0}"], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  pdit-shortcut-halfcheetah-medium: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", model.observation_shortcut=true], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  dt-walker2d-medium: {overrides: ["mixture={mujoco/walker2d: 1.0}", model.variant=dt], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  pdit-walker2d-medium: {overrides: ["mixture={mujoco/walker2d: 1.0}"], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  pdit-shortcut-walker2d-medium: {overrides: ["mixture={mujoco/walker2d: 1.0}", model.observation_shortcut=true], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
