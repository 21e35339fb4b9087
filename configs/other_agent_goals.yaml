# Goal images with another agent in view (the paper's appendix "Imitating human goal images": RA/RA
# reaches 5/5 goal images recorded with a human arm in view, RA/Pixel 0/5). Here the goal image of
# every push instance also shows a capsule arm reaching in from the image border near the goal
# (task push_other_agent, rac_core/sim/tasks/push_other_agent.py); its pixels are the goal's
# exclusion mask, which the ra cost ignores and the pixel cost cannot.
# The same seed, source, targets, models, collection and training settings as `rac demo`, so the
# demo's data, models and prediction table (runs/stages) are reused and only the episodes are new.
# Instances 0-19: the same object starts and goals as the demo's Franka push rows.
# `rac experiment transfer --config configs/other_agent_goals.yaml`
seed: 0
source: [so101]
targets: [franka]
models: [ra, vf_state]          # as the demo (its stages are reused); the controllers use ra only
control:
  task: push_other_agent
  episodes: 20
  steps: 10
  controllers:
    - {world_model: ra, cost: ra}
    - {world_model: ra, cost: pixel}
    - {world_model: simulator, cost: ra}      # ground-truth dynamics: what the planning budget reaches
    - {world_model: simulator, cost: pixel}
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5}
  paper: {RA/RA: "5/5 (real robot, human-arm goals)", RA/Pixel: 0/5}
