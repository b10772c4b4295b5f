# Imitate's accuracy check at the paper's scale of demonstrations: 4 tasks × 50 ground-truth
# episodes (320×240, seed 0) → pair labels on the xArm7 → one 64×48 dataset (~15 s). Then, per
# task, `psi train --dataset out/imitate/tasks50.safetensors --task T --holdout 15
# --epochs-scale 0.3`: trained on the kept ones of the first 35, the last 15 held out (the
# README's Imitate section has the numbers).
name: psi-imitate-accuracy
transport: inproc
nodes:
  - id: capture
    operator: capture.synthetic
    config: {tasks: [pick-place, pour, stir, draw], episodes: 50, seed: 0, width: 320, height: 240}
  - id: track
    operator: perceive.oracle
    inputs: {episode: capture/episode, ground_truth: capture/ground_truth}
  - id: simulate
    operator: simulate.label
    workers: 2
    config: {robot: xarm7}
    inputs: {trajectories: track/trajectories}
  - id: dataset
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../out/imitate/tasks50.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: track/trajectories, labels: simulate/labels}
