# The robot-aware cost in isolation (the paper's appendix): push with ground-truth dynamics
# (world_model: simulator), object-only goal images, the same task instances for every cost.
#   rac experiment cost-isolation --config configs/cost_isolation.yaml --out runs/cost_isolation
robot: franka
episodes: 50              # task instances, seeds seed .. seed + episodes - 1
seed: 0
steps: 5                  # actions per episode
success_threshold: 0.01   # metres: the object must end within 1 cm of its goal
goal_distance: 0.06       # metres (the paper's 10 cm push, scaled to the shared workspace)
action_bound: 0.03        # metres along x and y per action
lift_bound: 0.03          # metres up or down per action: the arm can rise out of view (0: fixed height)
# iCEM: 159 candidates per step, about half of CEM 100 x 3, and more successes with every cost
planner: {kind: cem, samples: 50, elites: 5, iterations: 3, horizon: 5, beta: 2.0, carry_over: 0.3, keep_best: true}
costs:
  ra: {kind: ra, ee_weight: 0.0}                                  # the paper's cost: robot pixels dropped
  ra_last_seen: {kind: ra, ee_weight: 0.0, hidden: last_seen}     # pixels under the robot keep their last visible value
  ra_inpaint: {kind: ra, ee_weight: 0.0, hidden: last_seen, never_seen: inpaint}  # and those never seen take the start frame inpainted
  pixel: {kind: pixel}
cameras:
  # The front camera zoomed onto the workspace (fovy 30 instead of 55): about 0.6 cm per pixel at the
  # table instead of 1.2, so a 1 cm miss is visible to an image cost.
  - {name: front, width: 64, height: 48, eye: [0.32, 0.22, 0.38], target: [-0.04, 0.0, 0.03], fovy_deg: 30}
threads: 0                # simulator threads (0: one per CPU)
device: cpu
gifs: true
