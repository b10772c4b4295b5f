# Perceive → Simulate on synthetic demonstrations, in one process: capture (640×480 RGB-D,
# the resolution the paper's tracking parameters are for) → model-free tracking
# (perceive.icp; one tracker per capture source) → pair labels on the xArm7 (a pool of two) →
# recorded. `psi run configs/perceive.yaml`, then `psi inspect out/perceive.mcap`.
# Swap `perceive.icp` for `perceive.model` to track with the objects' meshes.
name: psi-perceive
transport: inproc
nodes:
  - id: capture
    operator: capture.synthetic
    config: {tasks: [pick-place, pour, stir, draw], episodes: 2, seed: 0}
  - id: track
    operator: perceive.icp
    inputs:
      episode: capture/episode
      color: capture/color
      depth: capture/depth
      mask: capture/mask
  - id: simulate
    operator: simulate.label
    workers: 2
    config: {robot: xarm7}
    inputs:
      trajectories: track/trajectories
  - id: record
    operator: record.mcap
    config: {path: ../out/perceive.mcap}
    inputs:
      in: [track/tracks, track/trajectories, simulate/labels]
