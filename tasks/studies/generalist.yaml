name: generalist
description: >
  One `pdit` over all three domains (the `generalist` recipe: six BabyAI levels, three MuJoCo
  bodies on `medium` data, Pong and Breakout on `expert` data; 11,000 steps, about 1,000 per task)
  against single-task `pdit` and `dt` models of the same size trained 1,000 steps each on the same
  data (issue 12), and the paper's MuJoCo comparison on Walker2d `medium-replay`. The harness on
  the cards' seeds and target returns, 20 episodes per task, greedy, last checkpoint.
recipe: generalist
data:
  - {task: babyai/goto-redball, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/goto-local, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/pickup-loc, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/putnext-local, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/goto-obj, quality: expert, episodes: 3000, seed: 0}
  - {task: babyai/goto-seq, quality: expert, episodes: 3000, seed: 0}
  # DAgger-style recovery data: the 3,000-step PickupLoc model plays 0..16 steps, the bot finishes
  - {task: babyai/pickup-loc, quality: handover, episodes: 3000, seed: 0, model_run: pdit-pickup-loc-3000-steps}
  - {task: mujoco/hopper, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/halfcheetah, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium-replay, steps: 180000, train_steps: 300000, eval_every: 2000, seed: 0}
  - {task: atari/pong, quality: expert, steps: 120000, seed: 0}
  - {task: atari/breakout, quality: expert, steps: 120000, seed: 0}
evaluation:
  tasks: [babyai/goto-redball, babyai/goto-local, babyai/pickup-loc, babyai/putnext-local, babyai/goto-obj, babyai/goto-seq, mujoco/hopper, mujoco/halfcheetah, mujoco/walker2d, atari/pong, atari/breakout]
  episodes: 20
runs:
  generalist: {overrides: [], seeds: [0]}
  # the MuJoCo probe's lever (docs/generalist.md): the whole state as one perceiving token
  generalist-entries17: {overrides: [tokenizer.entries_per_patch=17], seeds: [0]}
  # the steps lever: three times as long (about 3,000 steps per task; 2.5 hours here, resumable)
  generalist-entries17-33000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=33000], seeds: [0]}
  pdit-goto-redball: {overrides: ["mixture={babyai/goto-redball: 1.0}", training.steps=1000], seeds: [0]}
  pdit-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", training.steps=1000], seeds: [0]}
  pdit-pickup-loc: {overrides: ["mixture={babyai/pickup-loc: 1.0}", training.steps=1000], seeds: [0]}
  pdit-putnext-local: {overrides: ["mixture={babyai/putnext-local: 1.0}", training.steps=1000], seeds: [0]}
  pdit-goto-obj: {overrides: ["mixture={babyai/goto-obj: 1.0}", training.steps=1000], seeds: [0]}
  pdit-goto-seq: {overrides: ["mixture={babyai/goto-seq: 1.0}", training.steps=1000], seeds: [0]}
  pdit-hopper: {overrides: ["mixture={mujoco/hopper: 1.0}", training.steps=1000], seeds: [0]}
  pdit-halfcheetah: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", training.steps=1000], seeds: [0]}
  pdit-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", training.steps=1000], seeds: [0]}
  pdit-pong: {overrides: ["mixture={atari/pong: 1.0}", training.steps=1000], seeds: [0]}
  pdit-breakout: {overrides: ["mixture={atari/breakout: 1.0}", training.steps=1000], seeds: [0]}
  pdit-walker2d-medium-replay: {overrides: ["mixture={mujoco/walker2d: 1.0}", datasets.mujoco/walker2d=medium-replay, training.steps=1000], seeds: [0]}
  dt-goto-redball: {overrides: ["mixture={babyai/goto-redball: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-goto-local: {overrides: ["mixture={babyai/goto-local: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-pickup-loc: {overrides: ["mixture={babyai/pickup-loc: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-putnext-local: {overrides: ["mixture={babyai/putnext-local: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-goto-obj: {overrides: ["mixture={babyai/goto-obj: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-goto-seq: {overrides: ["mixture={babyai/goto-seq: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-hopper: {overrides: ["mixture={mujoco/hopper: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-halfcheetah: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-pong: {overrides: ["mixture={atari/pong: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-breakout: {overrides: ["mixture={atari/breakout: 1.0}", training.steps=1000, model.variant=dt], seeds: [0]}
  dt-walker2d-medium-replay: {overrides: ["mixture={mujoco/walker2d: 1.0}", datasets.mujoco/walker2d=medium-replay, training.steps=1000, model.variant=dt], seeds: [0]}
  # the single-task references of `generalist-entries17` on MuJoCo (the other domains' tokens do not change)
  pdit-entries17-hopper: {overrides: ["mixture={mujoco/hopper: 1.0}", training.steps=1000, tokenizer.entries_per_patch=17], seeds: [0]}
  pdit-entries17-halfcheetah: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", training.steps=1000, tokenizer.entries_per_patch=17], seeds: [0]}
  pdit-entries17-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", training.steps=1000, tokenizer.entries_per_patch=17], seeds: [0]}
  pdit-entries17-walker2d-medium-replay: {overrides: ["mixture={mujoco/walker2d: 1.0}", datasets.mujoco/walker2d=medium-replay, training.steps=1000, tokenizer.entries_per_patch=17], seeds: [0]}
  dt-entries17-hopper: {overrides: ["mixture={mujoco/hopper: 1.0}", training.steps=1000, tokenizer.entries_per_patch=17, model.variant=dt], seeds: [0]}
  dt-entries17-halfcheetah: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", training.steps=1000, tokenizer.entries_per_patch=17, model.variant=dt], seeds: [0]}
  dt-entries17-walker2d: {overrides: ["mixture={mujoco/walker2d: 1.0}", training.steps=1000, tokenizer.entries_per_patch=17, model.variant=dt], seeds: [0]}
  dt-entries17-walker2d-medium-replay: {overrides: ["mixture={mujoco/walker2d: 1.0}", datasets.mujoco/walker2d=medium-replay, training.steps=1000, tokenizer.entries_per_patch=17, model.variant=dt], seeds: [0]}
  # the single-task references of generalist-entries17-33000-steps: 3,000 steps each (MuJoCo:
  # five seeds for Hopper and Walker2d, the single-seed spread being as large as the gaps measured;
  # the further seeds were trained on the second collection, results/generalist/avx2-collection/,
  # to decide the release's ratios at 100 episodes and pdit against dt on Hopper: docs/generalist.md)
  pdit-goto-redball-3000-steps: {overrides: ["mixture={babyai/goto-redball: 1.0}", training.steps=3000], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  pdit-goto-local-3000-steps: {overrides: ["mixture={babyai/goto-local: 1.0}", training.steps=3000], seeds: [0, 1]}
  pdit-pickup-loc-3000-steps: {overrides: ["mixture={babyai/pickup-loc: 1.0}", training.steps=3000], seeds: [0]}
  pdit-putnext-local-3000-steps: {overrides: ["mixture={babyai/putnext-local: 1.0}", training.steps=3000], seeds: [0]}
  pdit-goto-obj-3000-steps: {overrides: ["mixture={babyai/goto-obj: 1.0}", training.steps=3000], seeds: [0]}
  pdit-goto-seq-3000-steps: {overrides: ["mixture={babyai/goto-seq: 1.0}", training.steps=3000], seeds: [0, 1, 2]}
  pdit-entries17-hopper-3000-steps: {overrides: ["mixture={mujoco/hopper: 1.0}", training.steps=3000, tokenizer.entries_per_patch=17], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]}
  pdit-entries17-halfcheetah-3000-steps: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", training.steps=3000, tokenizer.entries_per_patch=17], seeds: [0, 1, 2]}
  pdit-entries17-walker2d-3000-steps: {overrides: ["mixture={mujoco/walker2d: 1.0}", training.steps=3000, tokenizer.entries_per_patch=17], seeds: [0, 1, 2, 3, 4, 5, 6, 7]}
  pdit-pong-3000-steps: {overrides: ["mixture={atari/pong: 1.0}", training.steps=3000], seeds: [0]}
  pdit-breakout-3000-steps: {overrides: ["mixture={atari/breakout: 1.0}", training.steps=3000], seeds: [0]}
  # PickupLoc on its handover data (docs/generalist.md): does recovery data bring back the search?
  pdit-pickup-loc-handover-3000-steps: {overrides: ["mixture={babyai/pickup-loc: 1.0}", datasets.babyai/pickup-loc=handover, training.steps=3000], seeds: [0]}
  dt-goto-redball-3000-steps: {overrides: ["mixture={babyai/goto-redball: 1.0}", training.steps=3000, model.variant=dt], seeds: [0]}
  dt-goto-local-3000-steps: {overrides: ["mixture={babyai/goto-local: 1.0}", training.steps=3000, model.variant=dt], seeds: [0]}
  dt-pickup-loc-3000-steps: {overrides: ["mixture={babyai/pickup-loc: 1.0}", training.steps=3000, model.variant=dt], seeds: [0]}
  dt-putnext-local-3000-steps: {overrides: ["mixture={babyai/putnext-local: 1.0}", training.steps=3000, model.variant=dt], seeds: [0]}
  dt-goto-obj-3000-steps: {overrides: ["mixture={babyai/goto-obj: 1.0}", training.steps=3000, model.variant=dt], seeds: [0]}
  dt-goto-seq-3000-steps: {overrides: ["mixture={babyai/goto-seq: 1.0}", training.steps=3000, model.variant=dt], seeds: [0]}
  dt-entries17-hopper-3000-steps: {overrides: ["mixture={mujoco/hopper: 1.0}", training.steps=3000, tokenizer.entries_per_patch=17, model.variant=dt], seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]}
  dt-entries17-halfcheetah-3000-steps: {overrides: ["mixture={mujoco/halfcheetah: 1.0}", training.steps=3000, tokenizer.entries_per_patch=17, model.variant=dt], seeds: [0, 1, 2]}
  dt-entries17-walker2d-3000-steps: {overrides: ["mixture={mujoco/walker2d: 1.0}", training.steps=3000, tokenizer.entries_per_patch=17, model.variant=dt], seeds: [0, 1, 2, 3, 4]}
  dt-pong-3000-steps: {overrides: ["mixture={atari/pong: 1.0}", training.steps=3000, model.variant=dt], seeds: [0]}
  dt-breakout-3000-steps: {overrides: ["mixture={atari/breakout: 1.0}", training.steps=3000, model.variant=dt], seeds: [0]}
table: {kind: scores, multi_task: [generalist, generalist-entries17, generalist-entries17-33000-steps]}
