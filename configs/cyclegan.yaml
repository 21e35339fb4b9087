# The CycleGAN baseline of the paper's Table 2 (push: 60 % in simulation, following AVID): a CycleGAN
# translates the Franka's images into the SO-101's look, and the SO-101's VF+State model with the
# pixel cost plans on the translated images. Unlike RA/RA it needs target-robot data: 300 Franka
# random-policy episodes (9000 frames; the paper: about 1k videos, 12k frames) besides the SO-101's.
# The same seed, robots, models, collection and training settings as `rac demo`, so the demo's data,
# models and its VF+State/Pixel row are reused; new: the Franka episodes, the translator, the episodes.
# The pick_place section does the same for pick-and-place (the paper: CycleGAN 0 %).
# `rac experiment transfer --config configs/cyclegan.yaml`
seed: 0
source: [so101]
targets: [franka]
models: [ra, vf_state]
cyclegan:
  episodes: 300
  train: {steps: 5000}            # ngf 16, ndf 16, 3 residual blocks, batch 1 (CycleGANTrainConfig defaults)
control:
  episodes: 20
  steps: 10
  controllers:
    - {world_model: vf_state, cost: pixel}
    - {world_model: cyclegan, cost: pixel}
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5}
  paper: {VF+State/Pixel: "0 %", CycleGAN/Pixel: "60 %"}
pick_place:                       # the same section as configs/transfer.yaml's, so its data, 5-D models and VF+State rows are reused
  episodes: 300
  robots: [franka]
  control_episodes: 20
  views: [1, 2]
  ee_weight: 0.05
  controllers:
    - {world_model: vf_state, cost: pixel}
    - {world_model: cyclegan, cost: pixel}   # a translator trained on 300 Franka grasping episodes, both views through one generator
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5, keep_best: true}
