name: generalist-babyai-data
description: >
  The data lever on the 3x generalist (`generalist-entries17-33000-steps`, the generalist study's
  run, trained here again if its model is absent). That run had every step of each short BabyAI
  level's 3000 bot episodes (14,800 to 36,100 steps) in its loss 40 to 100 times; here it is
  fine-tuned 3,000 steps on the same eleven-task mixture with every BabyAI level's bot data four
  times as large, 12000 episodes (MuJoCo `medium` and Atari `expert` data unchanged). Its control
  is generalist-handover's `expert-3000-steps`, the same fine-tune on the 3000-episode data. The
  BabyAI datasets share names with the generalist study's, so run it in its own GENERALIST_HOME.
  The harness on the cards' seeds and first target, 20 episodes per task, greedy, last checkpoint,
  on BabyAI and MuJoCo (Atari's data does not change, and the base model plays it at random level).
recipe: generalist
data:
  - {task: babyai/goto-redball, quality: expert, episodes: 12000, seed: 0}
  - {task: babyai/goto-local, quality: expert, episodes: 12000, seed: 0}
  - {task: babyai/pickup-loc, quality: expert, episodes: 12000, seed: 0}
  - {task: babyai/putnext-local, quality: expert, episodes: 12000, seed: 0}
  - {task: babyai/goto-obj, quality: expert, episodes: 12000, seed: 0}
  - {task: babyai/goto-seq, quality: expert, episodes: 12000, seed: 0}
  - {task: mujoco/hopper, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/halfcheetah, quality: medium, steps: 200000, seed: 0}
  - {task: mujoco/walker2d, quality: medium, steps: 200000, seed: 0}
  - {task: atari/pong, quality: expert, steps: 120000, seed: 0}
  - {task: atari/breakout, quality: expert, steps: 120000, seed: 0}
evaluation:
  tasks: [babyai/goto-redball, babyai/goto-local, babyai/pickup-loc, babyai/putnext-local, babyai/goto-obj, babyai/goto-seq, mujoco/hopper, mujoco/halfcheetah, mujoco/walker2d]
  episodes: 20
runs:
  # the generalist study's 3x run, the model every fine-tune starts from (290 min here)
  generalist-entries17-33000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=33000], seeds: [0]}
  # 3,000 more steps from it, every BabyAI level on four times the bot episodes
  babyai-12000-episodes-3000-steps: {overrides: [tokenizer.entries_per_patch=17, training.steps=3000, training.init_from=runs/generalist-babyai-data/generalist-entries17-33000-steps-seed0/model], seeds: [0, 1]}
table: {kind: scores}
