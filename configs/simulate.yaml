# The Simulate step on synthetic demonstrations, in one process: capture → ground-truth
# trajectories (perceive.oracle, standing in for the tracker) → pair labels on the xArm7 (a
# work pool of two) → recorded. `psi run configs/simulate.yaml`, then
# `psi inspect out/simulate.mcap`.
name: psi-simulate
transport: inproc
nodes:
  - id: capture
    operator: capture.synthetic
    config: {tasks: [pick-place, pour, stir, draw], episodes: 3, seed: 0, width: 160, height: 120}
  - id: track
    operator: perceive.oracle
    inputs:
      episode: capture/episode
      ground_truth: capture/ground_truth
  - id: simulate
    operator: simulate.label
    workers: 2
    config: {robot: xarm7}
    inputs:
      trajectories: track/trajectories
  - id: record
    operator: record.mcap
    config: {path: ../out/simulate.mcap}
    inputs:
      in: [track/trajectories, simulate/labels]
