"""MuJoCo tabletop simulation: scene, environment, tasks."""
