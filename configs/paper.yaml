# The paper's scale (PSI §4): 50 demonstrations per task at 640×480 (35 train, 15 held out, the
# paper's validation split), 1580 pretraining clips (as HOI4D's), the policy at 64×48 with the
# standard ResNet18s, the full schedules (1000 + 500 task-specific epochs, 800 + 200
# pretraining), data scaling at 15 / 25 / 35 demonstrations. Same graph as
# configs/laptop.yaml. On a 2-core machine this is days of training (41 policies, ~34 min each
# at 64×48 by `psi train --bench`): the evaluation trains on the CPU backend. A lab splits the
# graph with `machine:` (perception on the GPU box, labelling on many sim workers) and trains
# single policies on a GPU with `psi train --backend cuda`.
# The trackers skip frames under 150 points instead of the paper's 500: the 2 cm marker gives
# 250–700 points at 640×480, and 500 would skip most of its frames (the paper saw the same:
# "the small size of the marker gives too few 3D points for ICP to track well"). They erode no
# mask pixels instead of 5×5: the synthetic masks are exact, and 5×5 erosion leaves slivers of
# the 1.6 cm ladle handle and the 2 cm marker (`psi perceive eval --episodes 5 --min-points 150`
# at 640×480: stir grossly wrong in 5 of 5 episodes with `--erode-radius 2`, 4 with 1, 0 with 0;
# draw 4 of 5 with 2, 0 with 0). Masks from a segmenter on real video may need the erosion back.
# `psi run configs/paper.yaml` → report-paper/
name: psi-paper
transport: inproc
nodes:
  - id: capture
    operator: capture.synthetic
    config: {tasks: [pick-place, pour, stir, draw], episodes: 70, seed: 0}
  - id: clips
    operator: capture.synthetic
    config: {pretraining: true, episodes: 1580, seed: 1000, first_stamp_s: 100000}
  - id: oracle
    operator: perceive.oracle
    inputs: {episode: capture/episode, ground_truth: capture/ground_truth}
  - id: icp
    operator: perceive.icp
    config: {min_points: 150, erode_radius: 0}
    inputs: {episode: capture/episode, color: capture/color, depth: capture/depth, mask: capture/mask}
  - id: model
    operator: perceive.model
    config: {min_points: 150, erode_radius: 0}
    inputs: {episode: capture/episode, color: capture/color, depth: capture/depth, mask: capture/mask}
  - id: clips-icp
    operator: perceive.icp
    config: {min_points: 150, erode_radius: 0}
    inputs: {episode: clips/episode, color: clips/color, depth: clips/depth, mask: clips/mask}
  - id: label-icp
    operator: simulate.label
    config: {robot: xarm7}
    inputs: {trajectories: icp/trajectories}
  - id: label-model
    operator: simulate.label
    config: {robot: xarm7}
    inputs: {trajectories: model/trajectories}
  - id: label-panda
    operator: simulate.label
    config: {robot: panda}
    inputs: {trajectories: model/trajectories}
  - id: label-gen3
    operator: simulate.label
    config: {robot: gen3}
    inputs: {trajectories: model/trajectories}
  - id: label-ur5e
    operator: simulate.label
    config: {robot: ur5e}
    inputs: {trajectories: model/trajectories}
  - id: label-oracle
    operator: simulate.label
    config: {robot: xarm7}
    inputs: {trajectories: oracle/trajectories}
  - id: label-clips
    operator: simulate.label
    config: {robot: xarm7}
    inputs: {trajectories: clips-icp/trajectories}
  - id: data-icp
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report-paper/datasets/icp.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: icp/trajectories, labels: label-icp/labels}
  - id: data-model
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report-paper/datasets/model.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-model/labels}
  - id: data-panda
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report-paper/datasets/panda.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-panda/labels}
  - id: data-gen3
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report-paper/datasets/gen3.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-gen3/labels}
  - id: data-ur5e
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report-paper/datasets/ur5e.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-ur5e/labels}
  - id: data-oracle
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report-paper/datasets/oracle.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: oracle/trajectories, labels: label-oracle/labels}
  - id: data-clips
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report-paper/datasets/clips.safetensors}
    inputs: {episode: clips/episode, color: clips/color, mask: clips/mask, trajectories: clips-icp/trajectories, labels: label-clips/labels}
  # Pretraining on the clips: one job, trained first (the task policies start from it).
  - id: pretrain-job
    operator: imitate.job
    config: {key: pretrain, schedule: pretrain, epochs_scale: 1.0, width: 64, height: 48, channels: 64, seed: 0}
    inputs: {samples: data-clips/samples}
  - id: pretrain
    operator: imitate.train
    config: {out: ../report-paper/policies}
    inputs: {jobs: pretrain-job/jobs}
  # The paper's tables: the plan (held-out split, a training job per policy, the trials), a
  # training pool, prediction, execution on the simulated arm, the report.
  - id: evaluate
    operator: eval.plan
    config:
      validation: 15
      test: 20
      robot: xarm7
      training: {width: 64, height: 48, channels: 64, epochs_scale: 1.0, seed: 0}
      ablation:
        - {samples: data-model, tracker: model}
        - {samples: data-icp, tracker: icp}
      # Diagnostics: the same policy trained on ground-truth trajectories (perception's share).
      reference: [{samples: data-oracle, tracker: oracle}]
      scaling: {samples: data-model, tracker: model, demos: [15, 25]}
      embodiments:
        - {robot: panda, samples: data-panda, tracker: model}
        - {robot: gen3, samples: data-gen3, tracker: model}
        - {robot: ur5e, samples: data-ur5e, tracker: model}
      pretraining:
        compare: {samples: data-model, tracker: model}
    inputs:
      samples: [data-oracle/samples, data-icp/samples, data-model/samples, data-panda/samples, data-gen3/samples, data-ur5e/samples]
      trajectories: [icp/trajectories, model/trajectories, oracle/trajectories]
      demos: oracle/trajectories
      episode: capture/episode
      color: capture/color
      mask: capture/mask
      pretrained: pretrain/policies
  - id: train
    operator: imitate.train
    config: {out: ../report-paper/policies}
    # A job trains one policy for minutes: a worker process holds one job besides the one it
    # runs (its input queue of 1), so a lab's training machines share the 42 jobs evenly.
    inputs: {jobs: {from: evaluate/jobs, queue: 1}}
  - id: predict
    operator: imitate.predict
    inputs: {policies: train/policies, requests: evaluate/requests, episode: capture/episode, color: capture/color, mask: capture/mask}
  - id: trials
    operator: execute.trials
    inputs: {trials: evaluate/trials, predictions: predict/predictions, episode: capture/episode, color: capture/color, mask: capture/mask, depth: capture/depth}
  - id: report
    operator: eval.report
    config: {out: ../report-paper}
    inputs:
      plan: evaluate/plan
      outcomes: trials/outcomes
      policies: [pretrain/policies, train/policies]
      demos: oracle/trajectories
      episode: capture/episode
      color: capture/color
      mask: capture/mask
      depth: capture/depth
