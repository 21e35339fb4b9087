# Companion of configs/other_agent_goals.yaml: the same controllers on push's own goal images (no agent
# in view), instances 0-19, so each row of other_agent_goals.yaml pairs with its clean-goal row. RA/RA's
# row is the demo's (reused); the rest are new. The demo's data and models are reused.
# `rac experiment transfer --config configs/other_agent_goals_clean.yaml`
seed: 0
source: [so101]
targets: [franka]
models: [ra, vf_state]
control:
  task: push
  episodes: 20
  steps: 10
  controllers:
    - {world_model: ra, cost: ra}
    - {world_model: ra, cost: pixel}
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5}
