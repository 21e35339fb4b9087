# Zero-shot push with the Franka: robot-aware cost, CEM planner, the scene's main camera.
# world_model: `static` needs no training; after `rac train` point a learned kind at its checkpoint:
#   world_model: {kind: ra, checkpoint: runs/so101/ra/checkpoint.pt}
robot: {kind: franka}
world_model: {kind: static, action_dim: 2}
cost: {kind: ra, ee_weight: 0.0}
planner: {kind: cem, samples: 300, elites: 10, iterations: 10, horizon: 5}
cameras:
  - {name: front, width: 64, height: 48, eye: [0.32, 0.22, 0.38], target: [-0.04, 0.0, 0.03], fovy_deg: 55}
action: {low: [-0.03, -0.03], high: [0.03, 0.03]}
device: cpu
seed: 0
# stop: {ratio: 0.65}   # end an episode once the camera sees the goal reached (the experiments' default; docs/config.md)
