# The main job (configs/laptop.yaml, node for node) placed on a lab's machines, streams over
# zenoh. Multicast scouting is always off: peers meet through the endpoints on the command line.
#
#   capture-host   capture, clips, capture-objects, capture-camera: the demonstrations
#                  (synthetic here; capture.folder for episode folders, or `psi replay` of a
#                  recording)
#   gpu-box        oracle*, icp, model*, clips-icp: tracking
#   sim-worker     label-*: Simulate as distributed pools; start any number of these
#                  processes, on any machines, whenever you like (they join and leave mid-run)
#   train-worker   train: the task policies, one job per policy; any number of these too (the
#                  robot PC, the GPU box with `--set train.config.backend=cuda`, spare machines)
#   robot-pc       datasets, pretraining, the evaluation's plan, prediction, trials, the report
#
# Every machine needs the same `psi` binary and this file, nothing else (robots and task
# criteria are built in). Each process listens where the others can reach it and connects to
# the fixed hosts; start them in any order. On four hosts (10.0.0.1 … 10.0.0.4):
#   psi run configs/lab.yaml --machine capture-host --listen tcp/10.0.0.1:7447
#   psi run configs/lab.yaml --machine gpu-box  --listen tcp/10.0.0.2:7447 --connect tcp/10.0.0.1:7447
#   psi run configs/lab.yaml --machine robot-pc --listen tcp/10.0.0.3:7447 --connect tcp/10.0.0.1:7447 --connect tcp/10.0.0.2:7447
#   psi run configs/lab.yaml --machine sim-worker   --connect tcp/10.0.0.1:7447 --connect tcp/10.0.0.2:7447 --connect tcp/10.0.0.3:7447
#   psi run configs/lab.yaml --machine train-worker --connect tcp/10.0.0.1:7447 --connect tcp/10.0.0.2:7447 --connect tcp/10.0.0.3:7447
# (the last two on 10.0.0.4, as many times as it has cores to spare). On one host, in five
# terminals: the same with 127.0.0.1 and ports 7447, 7448, 7449. Without --machine the whole
# graph runs in one process, as configs/laptop.yaml does, and gives the same report.
name: psi-lab
transport: zenoh
zenoh:
  namespace: psi/lab
  peer_timeout_s: 120
nodes:
  - id: capture
    operator: capture.synthetic
    machine: capture-host
    config: {tasks: [pick-place, pour, stir, draw], episodes: 40, seed: 0, width: 640, height: 480}
  - id: clips
    operator: capture.synthetic
    machine: capture-host
    config: {pretraining: true, episodes: 150, seed: 1000, width: 320, height: 240, first_stamp_s: 100000}
  # The generalisation rows' episodes: the test split's seeds (20–39) with each task's
  # held-out object, and again from a moved camera (8 cm further back and 8 cm higher).
  - id: capture-objects
    operator: capture.synthetic
    machine: capture-host
    config: {tasks: [pick-place, pour, stir, draw], episodes: 20, seed: 20, width: 640, height: 480, objects: held-out, variant: objects, first_stamp_s: 200000}
  - id: capture-camera
    operator: capture.synthetic
    machine: capture-host
    config: {tasks: [pick-place, pour, stir, draw], episodes: 20, seed: 20, width: 640, height: 480, camera: {eye: [0.16, -0.45, 0.58], target: [0.5, 0.05, 0.04]}, variant: camera, first_stamp_s: 300000}
  - id: oracle
    operator: perceive.oracle
    machine: gpu-box
    inputs: {episode: capture/episode, ground_truth: capture/ground_truth}
  - id: icp
    operator: perceive.icp
    machine: gpu-box
    config: {min_points: 150, erode_radius: 0, max_points: 1500}
    inputs: {episode: capture/episode, color: capture/color, depth: capture/depth, mask: capture/mask}
  - id: model
    operator: perceive.model
    machine: gpu-box
    config: {min_points: 150, erode_radius: 0, max_points: 1500}
    inputs: {episode: capture/episode, color: capture/color, depth: capture/depth, mask: capture/mask}
  - id: clips-icp
    operator: perceive.icp
    machine: gpu-box
    config: {min_points: 60, erode_radius: 0}
    inputs: {episode: clips/episode, color: clips/color, depth: clips/depth, mask: clips/mask}
  - id: oracle-objects
    operator: perceive.oracle
    machine: gpu-box
    inputs: {episode: capture-objects/episode, ground_truth: capture-objects/ground_truth}
  - id: model-objects
    operator: perceive.model
    machine: gpu-box
    config: {min_points: 150, erode_radius: 0, max_points: 1500}
    inputs: {episode: capture-objects/episode, color: capture-objects/color, depth: capture-objects/depth, mask: capture-objects/mask}
  - id: oracle-camera
    operator: perceive.oracle
    machine: gpu-box
    inputs: {episode: capture-camera/episode, ground_truth: capture-camera/ground_truth}
  - id: model-camera
    operator: perceive.model
    machine: gpu-box
    config: {min_points: 150, erode_radius: 0, max_points: 1500}
    inputs: {episode: capture-camera/episode, color: capture-camera/color, depth: capture-camera/depth, mask: capture-camera/mask}
  - id: label-icp
    operator: simulate.label
    machine: sim-worker
    pool: true
    config: {robot: xarm7}
    inputs: {trajectories: icp/trajectories}
  - id: label-model
    operator: simulate.label
    machine: sim-worker
    pool: true
    config: {robot: xarm7}
    inputs: {trajectories: model/trajectories}
  - id: label-panda
    operator: simulate.label
    machine: sim-worker
    pool: true
    config: {robot: panda}
    inputs: {trajectories: model/trajectories}
  - id: label-gen3
    operator: simulate.label
    machine: sim-worker
    pool: true
    config: {robot: gen3}
    inputs: {trajectories: model/trajectories}
  - id: label-ur5e
    operator: simulate.label
    machine: sim-worker
    pool: true
    config: {robot: ur5e}
    inputs: {trajectories: model/trajectories}
  - id: label-oracle
    operator: simulate.label
    machine: sim-worker
    pool: true
    config: {robot: xarm7}
    inputs: {trajectories: oracle/trajectories}
  - id: label-clips
    operator: simulate.label
    machine: sim-worker
    pool: true
    config: {robot: xarm7}
    inputs: {trajectories: clips-icp/trajectories}
  - id: data-icp
    operator: imitate.dataset
    machine: robot-pc
    config: {width: 64, height: 48, path: ../report/datasets/icp.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: icp/trajectories, labels: label-icp/labels}
  - id: data-model
    operator: imitate.dataset
    machine: robot-pc
    config: {width: 64, height: 48, path: ../report/datasets/model.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-model/labels}
  - id: data-panda
    operator: imitate.dataset
    machine: robot-pc
    config: {width: 64, height: 48, path: ../report/datasets/panda.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-panda/labels}
  - id: data-gen3
    operator: imitate.dataset
    machine: robot-pc
    config: {width: 64, height: 48, path: ../report/datasets/gen3.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-gen3/labels}
  - id: data-ur5e
    operator: imitate.dataset
    machine: robot-pc
    config: {width: 64, height: 48, path: ../report/datasets/ur5e.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: model/trajectories, labels: label-ur5e/labels}
  - id: data-oracle
    operator: imitate.dataset
    machine: robot-pc
    config: {width: 64, height: 48, path: ../report/datasets/oracle.safetensors}
    inputs: {episode: capture/episode, color: capture/color, mask: capture/mask, trajectories: oracle/trajectories, labels: label-oracle/labels}
  - id: data-clips
    operator: imitate.dataset
    machine: robot-pc
    config: {width: 64, height: 48, path: ../report/datasets/clips.safetensors}
    inputs: {episode: clips/episode, color: clips/color, mask: clips/mask, trajectories: clips-icp/trajectories, labels: label-clips/labels}
  # Pretraining on the clips: one job, trained first (the task policies start from it).
  - id: pretrain-job
    operator: imitate.job
    machine: robot-pc
    config: {key: pretrain, schedule: pretrain, epochs_scale: 0.2, lr: 0.001, width: 64, height: 48, channels: 16, seed: 0, goal_skip: true}
    inputs: {samples: data-clips/samples}
  - id: pretrain
    operator: imitate.train
    machine: robot-pc
    config: {out: ../report/policies}
    inputs: {jobs: pretrain-job/jobs}
  # The paper's tables: the plan (held-out split, a training job per policy, the trials), a
  # training pool, prediction, execution on the simulated arm, the report.
  - id: evaluate
    operator: eval.plan
    machine: robot-pc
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
    machine: train-worker
    pool: true
    config: {out: ../report/policies}
    # A job trains one policy for minutes: a worker process holds one job besides the one it
    # runs (its input queue of 1), so a lab's training machines share the 42 jobs evenly.
    inputs: {jobs: {from: evaluate/jobs, queue: 1}}
  - id: predict
    operator: imitate.predict
    machine: robot-pc
    inputs: {policies: train/policies, requests: evaluate/requests, episode: [capture/episode, capture-objects/episode, capture-camera/episode], color: [capture/color, capture-objects/color, capture-camera/color], mask: [capture/mask, capture-objects/mask, capture-camera/mask]}
  - id: trials
    operator: execute.trials
    machine: robot-pc
    inputs: {trials: evaluate/trials, predictions: predict/predictions, episode: [capture/episode, capture-objects/episode, capture-camera/episode], color: [capture/color, capture-objects/color, capture-camera/color], mask: [capture/mask, capture-objects/mask, capture-camera/mask], depth: [capture/depth, capture-objects/depth, capture-camera/depth]}
  - id: report
    operator: eval.report
    machine: robot-pc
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
