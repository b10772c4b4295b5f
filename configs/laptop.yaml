# The main job: the whole PSI pipeline in one process on synthetic demonstrations, ending in
# the paper's tables (simulation proxy evaluation) in report/. `psi run configs/laptop.yaml`
#
# capture (4 tasks × 20 episodes, 640×480 RGB-D; 150 pretraining clips at 320×240)
#   → perceive.icp and perceive.model (6-DoF tracking), perceive.oracle (ground truth: the
#     held-out demonstrations the task criteria compare with, and a reference training set)
#   → simulate.label (K = 8 anchor grasps per trajectory; xArm7 for both trackers, and Panda,
#     Gen3, UR5e on the model-based trajectories)
#   → imitate.dataset (training samples per tracker and robot)
#   → pretrain-job → pretrain: the policy pretrained on the clips
#   → evaluate (eval.plan): the held-out split, one training job per row's policy (trained on
#     the 12 training episodes per task, from the pretrained policy), its trials on the 8
#     held-out ones → train (imitate.train, a pool: `--set train.workers=N`) → predict →
#     trials (candidate grasps → nearest-anchor selection → the predicted motion on the
#     simulated arm → the task criterion) → report (eval.report: the tables in report/).
# capture-objects, capture-camera (the test seeds again, with each task's held-out object /
#   from a moved camera) → model-objects, model-camera, oracle-* → the generalisation rows:
#   full PSI's policy on episodes unlike any it trained on.
#
# Laptop scale (the paper's in configs/paper.yaml): 12 training demos per task instead of
# 35; 8 validation episodes (seeds 12–19: the settings below were tuned on them) and 20 test
# episodes (seeds 20–39: reported, never tuned on; the paper evaluates 20 real trials). 8 % of
# the episodes are hard cases for tracking (capture's default): seed 6 of each task's training
# episodes (the hand occludes the object), seed 18 of the validation ones (fast motion) and
# seed 31 of the test ones. The task episodes are
# 640×480 like the paper's D455 video: at 320×240 the 1.6 cm ladle handle is 4–5 px wide and
# the 2 cm marker 8–10 px, and the trackers lost them in half the stir and draw episodes. The
# trackers erode no mask pixels (synthetic masks are exact; the paper's 5×5 erosion leaves
# slivers of the handle and the marker), skip frames under 150 points (the paper's 500 would
# skip most of the marker's), and thin frames over 1,500 points evenly over the mask: a
# bottle's ~5,000 cost three times the tracking time and fix its pose no better, while the
# marker keeps all of its few hundred. The pretraining clips (pick-and-place of large objects)
# stay at 320×240, 60 points. The policy at 64×48 input with ResNet18s of base width 16
# instead of 64, the task schedule at 0.1× its epochs (100 + 50) and so at 10× the paper's
# learning rate (1e-3: a tenth of the steps at 1e-4 leaves the goal embedding where it
# started, and the policy near the mean training trajectory), the pretraining schedule at
# 0.2× (160 + 40), also at 1e-3 (fine-tuned from it, the held-out error fell on all four
# tasks: pick-place 61.5 → 48.9 mm against pretraining at 1e-4). Not the paper's network: a
# linear path from the goal features to the waypoints (`goal_skip`), fitted by least squares
# before training, which the network corrects (held-out error from 12 demonstrations fell
# 19–41 % on the four tasks; see the README's Imitate section).
name: psi-laptop
transport: inproc
nodes:
  - id: capture
    operator: capture.synthetic
    config: {tasks: [pick-place, pour, stir, draw], episodes: 40, seed: 0, width: 640, height: 480}
  - id: clips
    operator: capture.synthetic
    config: {pretraining: true, episodes: 150, seed: 1000, width: 320, height: 240, first_stamp_s: 100000}
  # The generalisation rows' episodes: the test split's seeds (20–39) with each task's
  # held-out object, and again from a moved camera (8 cm further back and 8 cm higher).
  - id: capture-objects
    operator: capture.synthetic
    config: {tasks: [pick-place, pour, stir, draw], episodes: 20, seed: 20, width: 640, height: 480, objects: held-out, variant: objects, first_stamp_s: 200000}
  - id: capture-camera
    operator: capture.synthetic
    config: {tasks: [pick-place, pour, stir, draw], episodes: 20, seed: 20, width: 640, height: 480, camera: {eye: [0.16, -0.45, 0.58], target: [0.5, 0.05, 0.04]}, variant: camera, first_stamp_s: 300000}
  - id: oracle
    operator: perceive.oracle
    inputs: {episode: capture/episode, ground_truth: capture/ground_truth}
  - id: icp
    operator: perceive.icp
    config: {min_points: 150, erode_radius: 0, max_points: 1500}
    inputs: {episode: capture/episode, color: capture/color, depth: capture/depth, mask: capture/mask}
  - id: model
    operator: perceive.model
    config: {min_points: 150, erode_radius: 0, max_points: 1500}
    inputs: {episode: capture/episode, color: capture/color, depth: capture/depth, mask: capture/mask}
  - id: clips-icp
    operator: perceive.icp
    config: {min_points: 60, erode_radius: 0}
    inputs: {episode: clips/episode, color: clips/color, depth: clips/depth, mask: clips/mask}
  - id: oracle-objects
    operator: perceive.oracle
    inputs: {episode: capture-objects/episode, ground_truth: capture-objects/ground_truth}
  - id: model-objects
    operator: perceive.model
    config: {min_points: 150, erode_radius: 0, max_points: 1500}
    inputs: {episode: capture-objects/episode, color: capture-objects/color, depth: capture-objects/depth, mask: capture-objects/mask}
  - id: oracle-camera
    operator: perceive.oracle
    inputs: {episode: capture-camera/episode, ground_truth: capture-camera/ground_truth}
  - id: model-camera
    operator: perceive.model
    config: {min_points: 150, erode_radius: 0, max_points: 1500}
    inputs: {episode: capture-camera/episode, color: capture-camera/color, depth: capture-camera/depth, mask: capture-camera/mask}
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
    config: {width: 64, height: 48, path: ../report/datasets/icp.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: icp/trajectories, labels: label-icp/labels}
  - id: data-model
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report/datasets/model.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-model/labels}
  - id: data-panda
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report/datasets/panda.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-panda/labels}
  - id: data-gen3
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report/datasets/gen3.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-gen3/labels}
  - id: data-ur5e
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report/datasets/ur5e.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-ur5e/labels}
  - id: data-oracle
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report/datasets/oracle.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: oracle/trajectories, labels: label-oracle/labels}
  - id: data-clips
    operator: imitate.dataset
    config: {width: 64, height: 48, path: ../report/datasets/clips.safetensors}
    inputs: {episode: clips/episode, color: clips/color, mask: clips/mask, trajectories: clips-icp/trajectories, labels: label-clips/labels}
  # Pretraining on the clips: one job, trained first (the task policies start from it).
  - id: pretrain-job
    operator: imitate.job
    config: {key: pretrain, schedule: pretrain, epochs_scale: 0.2, lr: 0.001, width: 64, height: 48, channels: 16, seed: 0, goal_skip: true}
    inputs: {samples: data-clips/samples}
  - id: pretrain
    operator: imitate.train
    config: {out: ../report/policies}
    inputs: {jobs: pretrain-job/jobs}
  # The paper's tables: the plan (held-out split, a training job per policy, the trials), a
  # training pool, prediction, execution on the simulated arm, the report.
  - id: evaluate
    operator: eval.plan
    config:
      validation: 8
      test: 20
      robot: xarm7
      training: {width: 64, height: 48, channels: 16, epochs_scale: 0.1, lr: 0.001, seed: 0, goal_skip: true}
      ablation:
        - {samples: data-model, tracker: model}
        - {samples: data-icp, tracker: icp}
      # Diagnostics: the same policy trained on ground-truth trajectories (perception's share).
      reference: [{samples: data-oracle, tracker: oracle}]
      scaling: {samples: data-model, tracker: model, demos: [4, 8]}
      embodiments:
        - {robot: panda, samples: data-panda, tracker: model}
        - {robot: gen3, samples: data-gen3, tracker: model}
        - {robot: ur5e, samples: data-ur5e, tracker: model}
      pretraining:
        compare: {samples: data-model, tracker: model}
      # Full PSI's policy on episodes unlike any it trained on (test seeds).
      generalisation:
        - {method: held-out objects, variant: objects, samples: data-model, tracker: model-objects}
        - {method: moved camera, variant: camera, samples: data-model, tracker: model-camera}
    inputs:
      samples: [data-oracle/samples, data-icp/samples, data-model/samples, data-panda/samples, data-gen3/samples, data-ur5e/samples]
      trajectories: [icp/trajectories, model/trajectories, oracle/trajectories, model-objects/trajectories, model-camera/trajectories]
      demos: [oracle/trajectories, oracle-objects/trajectories, oracle-camera/trajectories]
      episode: [capture/episode, capture-objects/episode, capture-camera/episode]
      color: [capture/color, capture-objects/color, capture-camera/color]
      mask: [capture/mask, capture-objects/mask, capture-camera/mask]
      pretrained: pretrain/policies
  - id: train
    operator: imitate.train
    config: {out: ../report/policies}
    # A job trains one policy for minutes: a worker process holds one job besides the one it
    # runs (its input queue of 1), so a lab's training machines share the 42 jobs evenly.
    inputs: {jobs: {from: evaluate/jobs, queue: 1}}
  - id: predict
    operator: imitate.predict
    inputs: {policies: train/policies, requests: evaluate/requests, episode: [capture/episode, capture-objects/episode, capture-camera/episode], color: [capture/color, capture-objects/color, capture-camera/color], mask: [capture/mask, capture-objects/mask, capture-camera/mask]}
  - id: trials
    operator: execute.trials
    inputs: {trials: evaluate/trials, predictions: predict/predictions, episode: [capture/episode, capture-objects/episode, capture-camera/episode], color: [capture/color, capture-objects/color, capture-camera/color], mask: [capture/mask, capture-objects/mask, capture-camera/mask], depth: [capture/depth, capture-objects/depth, capture-camera/depth]}
  - id: report
    operator: eval.report
    config: {out: ../report}
    inputs:
      plan: evaluate/plan
      outcomes: trials/outcomes
      policies: [pretrain/policies, train/policies]
      demos: [oracle/trajectories, oracle-objects/trajectories, oracle-camera/trajectories]
      episode: [capture/episode, capture-objects/episode, capture-camera/episode]
      color: [capture/color, capture-objects/color, capture-camera/color]
      mask: [capture/mask, capture-objects/mask, capture-camera/mask]
      depth: [capture/depth, capture-objects/depth, capture-camera/depth]
