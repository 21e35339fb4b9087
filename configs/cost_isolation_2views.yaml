# The cost study with a second view: the paper's remedy for the robot-aware cost's occlusion minimum
# (a hand over the object hides it from the front camera, not from the side). Every cost is the
# multiview cost over the front and the side camera, both zoomed onto the workspace.
#   rac experiment cost-isolation --config configs/cost_isolation_2views.yaml --out runs/cost_isolation_2views
robot: franka
episodes: 50              # task instances, seeds seed .. seed + episodes - 1
seed: 0
steps: 5                  # actions per episode
success_threshold: 0.01   # metres: the object must end within 1 cm of its goal
goal_distance: 0.06       # metres (the paper's 10 cm push, scaled to the shared workspace)
action_bound: 0.03        # metres along x and y per action
lift_bound: 0.03          # metres up or down per action: the arm can rise out of view (0: fixed height)
planner: {kind: cem, samples: 50, elites: 5, iterations: 3, horizon: 5, beta: 2.0, carry_over: 0.3, keep_best: true}
costs:
  ra: {kind: multiview, inner: {kind: ra, ee_weight: 0.0}}
  pixel: {kind: multiview, inner: {kind: pixel}}
cameras:
  - {name: front, width: 64, height: 48, eye: [0.32, 0.22, 0.38], target: [-0.04, 0.0, 0.03], fovy_deg: 30}
  - {name: side, width: 64, height: 48, eye: [0.0, 0.45, 0.45], target: [-0.02, 0.0, 0.02], fovy_deg: 30}
threads: 0                # simulator threads (0: one per CPU)
device: cpu
gifs: true
