name: babyai-binding-probe
description: >
  Where the mission meets the grid (issue 15, docs/babyai.md): on PutNextLocal alone, with the data
  lever's 12000 bot episodes, `pdit` against `dt` for 3000 steps, with the grid's channel planes
  mapped linearly from their raw ids (`plane`, the table's tokenization) or one-hot per cell
  (`onehot`: every (cell, id) pair its own embedding, summed over the view), then the paper's one
  token per cell, six layers and dropout 0, then the observation shortcut (the flat map dt decides
  from, beside the integration tokens; beyond the paper); success over 100 evaluation episodes.
  Its dataset shares its name with the table's, so run it in the data lever's GENERALIST_HOME.
recipe: babyai-putnext-probe
overrides: [optimizer.lr=1.0e-3, training.steps=3000, checkpoint.every=1000]
data:
  - {task: babyai/putnext-local, quality: expert, episodes: 12000, seed: 0}
evaluation:
  tasks: [babyai/putnext-local]
  episodes: 100
runs:
  pdit-plane: {overrides: [model.variant=pdit, tokenizer.grid_mode=plane], seeds: [0, 1]}
  dt-plane: {overrides: [model.variant=dt, tokenizer.grid_mode=plane], seeds: [0, 1]}
  pdit-onehot: {overrides: [model.variant=pdit, tokenizer.grid_mode=onehot], seeds: [0]}
  dt-onehot: {overrides: [model.variant=dt, tokenizer.grid_mode=onehot], seeds: [0]}
  # the paper's tokenization (one token per cell), and the depth the paper's preset has (6 layers)
  pdit-cell: {overrides: [model.variant=pdit, tokenizer.grid_mode=cell], seeds: [0]}
  pdit-plane-layers6: {overrides: [model.variant=pdit, tokenizer.grid_mode=plane, model.n_layers=6], seeds: [0]}
  dt-plane-layers6: {overrides: [model.variant=dt, tokenizer.grid_mode=plane, model.n_layers=6], seeds: [0]}
  pdit-plane-dropout0: {overrides: [model.variant=pdit, tokenizer.grid_mode=plane, model.dropout=0.0], seeds: [0]}
  # how the observation reaches the decider: beside the integration tokens, the flat map dt decides
  # from (model.observation_shortcut, beyond the paper)
  pdit-plane-shortcut: {overrides: [model.variant=pdit, tokenizer.grid_mode=plane, model.observation_shortcut=true], seeds: [0, 1]}
