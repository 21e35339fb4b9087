# Pick-and-place with ground-truth dynamics on the Franka: the `simulator` world model (MuJoCo
# itself) plans with the robot-aware cost, so the row measures the task set-up, cost and search,
# not a learned model. Run it with
#   rac control --config configs/pick_place_franka.yaml --task pick_place --episodes 20
# Swap the world model for a trained 5-D one (world_model: {kind: ra, checkpoint: ...}) to plan
# with learned dynamics on the same instances.
robot: {kind: franka}
world_model: {kind: simulator, action_dim: 5, task: pick_place}
# lambda = 0.05: the end-effector term (metres) weighs about as much as the world term; the yaw
# term turns the fingers to the block's faces, the gripper term meets each goal's gripper command.
cost: {kind: ra, ee_weight: 0.05, yaw_weight: 0.05, gripper_weight: 0.1}
planner: {kind: cem, samples: 100, elites: 10, iterations: 3, horizon: 5, keep_best: true}
cameras:
  - {name: front, width: 64, height: 48, eye: [0.32, 0.22, 0.38], target: [-0.04, 0.0, 0.03], fovy_deg: 55}
action:
  low: [-0.03, -0.03, -0.03, -0.4, 0.0]
  high: [0.03, 0.03, 0.03, 0.4, 1.0]
  binary_gripper: true
  gripper_at_deadline: true
device: cpu
seed: 0
