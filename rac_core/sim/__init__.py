"""MuJoCo tabletop simulation (see docs/sim.md).

| module | job |
|---|---|
| ``scene`` | the shared world (table, objects, platform, cameras) with a robot attached |
| ``hand`` | grasp-ready hand: finer collision pieces, gripper force |
| ``render`` | RGB, visible-robot masks, depth, robot-free images |
| ``ik`` | single-target IK for the control loop |
| ``motion`` | actuator commands of one action |
| ``env`` | ``TabletopEnv``: reset / step / observe / state / ``simulate`` |
| ``grasp`` | where an object sits in a robot's hand |
| ``tasks`` | push and pick-and-place |
| ``scripted`` | scripted reference controllers |
| ``collection`` | random-policy episodes for ``rac collect`` |
| ``robots`` | a registered robot's spec |
"""
