# rac experiment transfer: the paper's transfer tables at a scale a 2-core CPU runs in about three hours,
# plus the pick_place section: about 1 h of grasping data and two 5-D models, then per 20 Franka instances
# 9-12 min for a learned 1-view row, 10-14 min for a 2-view row, about 20 min for ground truth (1 view), 2-core CPU.
# Stages are cached in runs/stages: the demo's data, models and episodes are reused here.
# On a GPU: rac experiment transfer --preset paper --device cuda (and raise train.steps).
seed: 0
source: [so101]                 # world models are trained on SO-101 data only
targets: [franka, ur5]          # zero-shot: evaluation data and control, never training
models: [vf, vf_state, ra]      # Table 1 rows
collect: {episodes: 600, eval_episodes: 20, length: 30}
train: {preset: cpu, steps: 3000, batch_size: 16, lr: 0.001, schedule_k: 300}
samples: 3                      # best of 3 sampled futures
variants:                       # appendix: appearance and morphology changes of the source robot
  - {name: so101-recoloured, robot: so101, variant: {name: recoloured, colour: [0.15, 0.25, 0.8, 1.0]}}
  - {name: so101-long-forearm, robot: so101, variant: {name: long_forearm, link_scale: {lower_arm_link: 1.2}}}
mixes: [[so101, ur5]]           # Table 3: multi-robot pretraining, zero-shot to the Franka
finetune: {episodes: 200, steps: 1000, robots: [franka]}   # Table 3: few-shot fine-tuning
cyclegan: {episodes: 300, train: {steps: 5000}}   # Table 2's CycleGAN baseline: translators trained on 300 Franka episodes (push; grasping for pick_place)
control:                        # Table 2: zero-shot Franka push, the same instances for every controller
  robots: [franka]
  task: push
  episodes: 20
  steps: 10
  controllers:
    - {world_model: vf_state, cost: pixel}
    - {world_model: ra, cost: pixel}
    - {world_model: vf_state, cost: ra}
    - {world_model: ra, cost: ra}
    - {world_model: cyclegan, cost: pixel}    # the SO-101's VF+State model on Franka images translated to the SO-101's look
    # Table 3: the same push with the multi-robot pretrained and the fine-tuned models
    - {world_model: vf_state, cost: pixel, pretraining: [so101, ur5]}
    - {world_model: ra, cost: ra, pretraining: [so101, ur5]}
    - {world_model: vf_state, cost: pixel, finetuned: true}
    - {world_model: ra, cost: ra, finetuned: true}
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5}
pick_place:                     # Table 2's pick-and-place column and the appendix's 1 vs 2 views table
  episodes: 300                 # SO-101 grasping episodes (main + side view), 5-D actions
  robots: [franka, so101]       # zero-shot on the Franka; the SO-101 row is the paper's source-robot sanity check
  control_episodes: 20          # episodes per controller, robot and view count, the same instances 0-19
  views: [1, 2]
  ee_weight: 0.05
  controllers:
    - {world_model: ra, cost: ra}
    - {world_model: vf_state, cost: pixel, robots: [franka]}   # the baselines: zero-shot rows only
    - {world_model: ra, cost: pixel, robots: [franka]}
    - {world_model: simulator, cost: ra, robots: [franka]}     # ground-truth dynamics: what this planning budget reaches
    - {world_model: cyclegan, cost: pixel, robots: [franka]}
  planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5, keep_best: true}
