# Zero-shot push on the other shipped robots with the demo's SO-101 world models: no data of these
# robots is trained on, none is tuned for. Same seed and training settings as `rac demo`, so its
# collected data and trained models (runs/stages) are reused; only these robots' evaluation data and
# push episodes are new. `rac experiment transfer --config configs/zero_shot_robots.yaml`
seed: 0
source: [so101]
targets: [ur5, kinova, z1]
models: [ra, vf_state]
control:                        # the demo's controllers, planner and task, on each target
  robots: [kinova, z1]          # the UR5 column is prediction only here
  task: push
  episodes: 20
  steps: 10
  controllers:
    - {world_model: ra, cost: ra}
    - {world_model: vf_state, cost: pixel}
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5}
