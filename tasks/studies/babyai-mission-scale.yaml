name: babyai-mission-scale
description: >
  Does scale make `pdit` read BabyAI's missions (issue 12, docs/babyai.md)? The three mission
  levers of `babyai-film-probe` (FiLM, no return-to-go, contrast data) left every GoToLocal model's
  successes as search at 3000 steps on 12000 bot episodes: shown another episode's mission, each
  succeeded about as often. This study takes the plain `pdit` and the FiLM `pdit` of that probe,
  and `dt`, to the BabyAI table's longest runs, 16000 steps (5.3x), on four times the bot
  episodes (48000), so the windows drawn per step of data stay close to the probe's (4.4 against
  3.3) and the steps do not buy only overfitting. Same recipe otherwise: `small`, channel planes, K = 8, batch 64, lr 1e-3;
  10% held out for the mission-reliance tool; success over the harness's 100 episodes (the cards'
  seeds, target return 1, greedy, last checkpoint).
recipe: babyai-putnext-probe
overrides: [optimizer.lr=1.0e-3, training.steps=16000, checkpoint.every=2000, tokenizer.grid_mode=plane, heldout_fraction=0.1]
data:
  - {task: babyai/goto-local, quality: expert, episodes: 48000, seed: 0}
evaluation:
  tasks: [babyai/goto-local]
  episodes: 100
runs:
  pdit-goto-local-16000-steps: {overrides: ["mixture={babyai/goto-local: 1.0}"], seeds: [0]}
  pdit-film-goto-local-16000-steps: {overrides: ["mixture={babyai/goto-local: 1.0}", model.mission_film=true], seeds: [0]}
  # `dt` read PutNextLocal's mission where `pdit` did not (the binding probe): does it read
  # GoToLocal's at this scale?
  dt-goto-local-16000-steps: {overrides: ["mixture={babyai/goto-local: 1.0}", model.variant=dt], seeds: [0]}
