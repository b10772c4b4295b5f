# PSI's pretraining, on synthetic data in the spirit of HOI4D: pick-and-place clips of many
# object shapes and sizes (capture's pretraining set) → ground-truth trajectories → pair labels
# → training samples → the pretraining schedule (800 epochs on L_traj, then 200 on
# L_traj + 0.01 L_grasp; scaled to a tenth here — `epochs_scale: 1` and `episodes: 1580` for
# the paper's). Task-specific training then starts from it: `init: ../out/pretrain/policy` on an
# `imitate.train` node, or `psi train --init out/pretrain/policy`.
name: psi-pretrain
transport: inproc
nodes:
  - id: capture
    operator: capture.synthetic
    config: {pretraining: true, episodes: 60, seed: 1000, width: 320, height: 240}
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
  - id: dataset
    operator: imitate.dataset
    config: {path: ../out/pretrain/clips.safetensors}
    inputs:
      episode: capture/episode
      color: capture/color
      mask: capture/mask
      trajectories: track/trajectories
      labels: simulate/labels
  - id: job
    operator: imitate.job
    config: {key: policy, schedule: pretrain, epochs_scale: 0.1}
    inputs:
      samples: dataset/samples
  - id: train
    operator: imitate.train
    config: {out: ../out/pretrain}
    inputs:
      jobs: job/jobs
