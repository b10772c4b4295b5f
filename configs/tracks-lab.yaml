# The dataflow demo (synthetic tracks → a smoother pool → a report) split over three machines,
# streams over zenoh (multicast scouting is always off; peers meet through the endpoints given
# here or on the command line). The PSI pipeline itself on machines is configs/lab.yaml.
#   psi run configs/tracks-lab.yaml --machine capture-host --listen tcp/127.0.0.1:7447
#   psi run configs/tracks-lab.yaml --machine sim-worker   --listen tcp/127.0.0.1:7448 --connect tcp/127.0.0.1:7447
#   psi run configs/tracks-lab.yaml --machine robot-pc     --connect tcp/127.0.0.1:7447 --connect tcp/127.0.0.1:7448
# Without --machine the whole graph runs in one process (and is still published on zenoh).
name: psi-tracks-lab
transport: zenoh
zenoh:
  namespace: psi/lab1
  listen: [tcp/127.0.0.1:7447]
  peer_timeout_s: 30
nodes:
  - id: demos
    operator: demo.tracks
    machine: capture-host
    config: {episodes: 16, frames: 150, noise_m: 0.004, outlier_rate: 0.03, seed: 7}
  - id: smooth
    operator: demo.smooth
    machine: sim-worker
    workers: 2
    inputs:
      tracks: demos/tracks
  - id: report
    operator: demo.report
    machine: robot-pc
    config: {out: ../out/lab-report.json}
    inputs:
      observed: demos/tracks
      smoothed: {from: smooth/tracks, queue: 8}
