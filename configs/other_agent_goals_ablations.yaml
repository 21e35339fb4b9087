# Companion of configs/other_agent_goals.yaml: RA/RA on the same goal images without the exclusion mask
# (task field exclusion_mask: false), the ablation that shows what the mask does. RA/Pixel is not run
# again: the pixel cost never reads the mask, so its episodes would repeat those of other_agent_goals.yaml.
# The demo's data and models are reused. `rac experiment transfer --config configs/other_agent_goals_ablations.yaml`
seed: 0
source: [so101]
targets: [franka]
models: [ra, vf_state]
control:
  task: {kind: push_other_agent, exclusion_mask: false}
  episodes: 20
  steps: 10
  controllers:
    - {world_model: ra, cost: ra}
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5}
