# Capture alone, at the paper's scale: 4 tasks × 50 synthetic demonstrations at 640×480,
# rendered on every core and streamed to nobody. Times issue 5's goal (under a minute on this
# 2-core machine): `/usr/bin/time psi run configs/capture.yaml`.
name: psi-capture
transport: inproc
nodes:
  - id: capture
    operator: capture.synthetic
    config: {tasks: [pick-place, pour, stir, draw], episodes: 50, seed: 0, width: 640, height: 480, threads: 0}
