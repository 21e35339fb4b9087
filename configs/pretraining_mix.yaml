# Table 3's multi-robot pretraining row: the demo's world models trained on SO-101 data only beside the
# same kinds trained on SO-101 + UR5 data, both zero-shot on the Franka (never trained on). Same seed and
# training settings as `rac demo`, so its data, models and single-robot episodes (runs/stages) are reused;
# new are the UR5 training data, the two pretrained models and their Franka episodes.
# `rac experiment transfer --config configs/pretraining_mix.yaml`
seed: 0
source: [so101]
targets: [franka, ur5]
models: [ra, vf_state]
mixes: [[so101, ur5]]
control:                        # the same 20 instances for every controller
  robots: [franka]
  task: push
  episodes: 20
  steps: 10
  controllers:
    - {world_model: ra, cost: ra}
    - {world_model: vf_state, cost: pixel}
    - {world_model: ra, cost: ra, pretraining: [so101, ur5]}
    - {world_model: vf_state, cost: pixel, pretraining: [so101, ur5]}
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5}
