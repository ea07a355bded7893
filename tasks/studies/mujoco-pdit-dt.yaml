name: mujoco-pdit-dt
description: >
  The paper's MuJoCo claim (PDiT at least DT on every body) with both levers the MuJoCo probes
  found for `pdit` (docs/generalist.md): the whole state as one perceiving token
  (`tokenizer.entries_per_patch=17`, as the paper's released configs) and the observation
  shortcut (beyond the paper: the flat map `dt` decides from, added to every integration map's
  output), on all three bodies' `medium` data (two seeds each). Every row has the same network
  settings apart from the variant and the shortcut, and all train on one collection (today's
  shipped policies, fp32 on this machine): the generalist recipe cut to one body, 1,000 steps
  (the generalist's steps per task). The harness, 20 episodes on the cards' seeds, first target,
  greedy, last checkpoint. The `-medium-replay` rows ask the same on the paper's second dataset,
  where it claims its largest margin: each body's SAC replay buffer up to its medium point,
  collected on this machine (Walker2d's is the generalist study's, whose run was resumed once
  at 130k steps; an uninterrupted run stops elsewhere, so that buffer is not reproducible). They
  trained on the AVX-512 bf16 EPYC, so in bf16 (`auto`), where the `medium` rows had fp32.
recipe: generalist
overrides: [tokenizer.entries_per_patch=17, training.steps=1000]
data:
  - {task: mujoco/hopper, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/halfcheetah, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/hopper, quality: medium-replay, steps: 260000, train_steps: 300000, eval_every: 1000, seed: 0}
  - {task: mujoco/halfcheetah, quality: medium-replay, steps: 80000, train_steps: 300000, eval_every: 2000, seed: 0}
  - {task: mujoco/walker2d, quality: medium-replay, steps: 188000, train_steps: 300000, eval_every: 2000, seed: 0}
evaluation:
  tasks: [mujoco/hopper, mujoco/halfcheetah, mujoco/walker2d]
  episodes: 20
table: {kind: scores}
runs:
  dt-hopper: {overrides: ["mixture={mujoco/hopper: 1.0}", model.variant=dt], seeds: [0, 1]}
  pdit-hopper: {overrides: ["mixture={mujoco/hopper: 1.0}"], seeds: [0, 1]}
  pdit-shortcut-hopper: {overrides: ["mixture={mujoco/hopper: 1.0}", model.observation_shortcut=true], seeds: [0, 1]}
  dt-halfcheetah: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", model.variant=dt], seeds: [0, 1]}
  pdit-halfcheetah: {overrides: ["mixture={mujoco/halfcheetah: 1.0}"], seeds: [0, 1]}
  pdit-shortcut-halfcheetah: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", model.observation_shortcut=true], seeds: [0, 1]}
  dt-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", model.variant=dt], seeds: [0, 1]}
  pdit-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}"], seeds: [0, 1]}
  pdit-shortcut-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", model.observation_shortcut=true], seeds: [0, 1]}
  dt-hopper-medium-replay: {overrides: ["mixture={mujoco/hopper: 1.0}", datasets.mujoco/hopper=medium-replay, model.variant=dt], seeds: [0, 1, 2]}
  pdit-hopper-medium-replay: {overrides: ["mixture={mujoco/hopper: 1.0}", datasets.mujoco/hopper=medium-replay], seeds: [0, 1, 2]}
  dt-halfcheetah-medium-replay: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", datasets.mujoco/halfcheetah=medium-replay, model.variant=dt], seeds: [0, 1, 2]}
  pdit-halfcheetah-medium-replay: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", datasets.mujoco/halfcheetah=medium-replay], seeds: [0, 1, 2]}
  dt-walker2d-medium-replay: {overrides: ["mixture={mujoco/walker2d: 1.0}", datasets.mujoco/walker2d=medium-replay, model.variant=dt], seeds: [0, 1, 2, 3, 4]}
  pdit-walker2d-medium-replay: {overrides: ["mixture={mujoco/walker2d: 1.0}", datasets.mujoco/walker2d=medium-replay], seeds: [0, 1, 2, 3, 4]}
