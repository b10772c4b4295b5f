# The Imitate step on synthetic demonstrations, in one process: capture → ground-truth
# trajectories (perceive.oracle; swap in perceive.icp / perceive.model for perceived ones) →
# pair labels on the xArm7 (a pool of two) → training samples (written to a dataset file) →
# the policy, trained with the paper's task schedule scaled to a tenth (`epochs_scale: 1` for
# the paper's 1000 + 500 epochs). `psi run configs/imitate.yaml`, then
# `psi train --dataset out/imitate/pour.safetensors --holdout 15` to train again without the
# pipeline, or `psi predict --checkpoint out/imitate/policy EPISODE_DIR`.
name: psi-imitate
transport: inproc
nodes:
  - id: capture
    operator: capture.synthetic
    config: {tasks: [pour], episodes: 12, seed: 0, width: 320, height: 240}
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
    config: {path: ../out/imitate/pour.safetensors}
    inputs:
      episode: capture/episode
      color: capture/color
      mask: capture/mask
      trajectories: track/trajectories
      labels: simulate/labels
  - id: job
    operator: imitate.job
    config: {key: policy, schedule: task, epochs_scale: 0.1}
    inputs:
      samples: dataset/samples
  - id: train
    operator: imitate.train
    config: {out: ../out/imitate}
    inputs:
      jobs: job/jobs
