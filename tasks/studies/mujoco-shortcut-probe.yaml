name: mujoco-shortcut-probe
description: >
  The BabyAI binding probe's lever on MuJoCo (docs/babyai.md, docs/generalist.md): Hopper alone (and Walker2d alone, one seed),
  the MuJoCo probe's recipe and data size, `pdit` with `model.observation_shortcut=true` (beyond
  the paper: the flat map `dt` decides from, added to every integration map's output) beside
  `pdit` and `dt`, per-entry tokens. Its own baselines, since its collection (today's shipped
  policy, fp32 here) is not the MuJoCo probe's. The harness, 20 episodes on the cards' seeds, first
  target, greedy, last checkpoint.
recipe: generalist
overrides: ["mixture={mujoco/hopper: 1.0}", training.steps=1000]
data:
  - {task: mujoco/hopper, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium, steps: 200000, seed: 0}
evaluation:
  tasks: [mujoco/hopper, mujoco/walker2d]
  episodes: 20
table: {kind: scores}
runs:
  pdit: {overrides: [], seeds: [0, 1]}
  dt: {overrides: [model.variant=dt], seeds: [0, 1]}
  pdit-shortcut: {overrides: [model.observation_shortcut=true], seeds: [0, 1]}
  # the same three on a second body (seed 0)
  pdit-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}"], seeds: [0]}
  dt-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", model.variant=dt], seeds: [0]}
  pdit-shortcut-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", model.observation_shortcut=true], seeds: [0]}
