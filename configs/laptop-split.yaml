# The laptop pipeline split over two machines on zenoh: `capture` runs the source, `robot` the
# smoother and the report. Same name as configs/laptop.yaml, so the sample recording's stream
# (psi/psi-laptop/demos/tracks) can stand in for the capture machine:
#   psi run configs/laptop-split.yaml --machine robot --listen tcp/127.0.0.1:7447
#   psi replay recordings/laptop-tracks.mcap --connect tcp/127.0.0.1:7447
# (or, live: psi run configs/laptop-split.yaml --machine capture --connect tcp/127.0.0.1:7447)
name: psi-laptop
transport: zenoh
zenoh: {namespace: psi, peer_timeout_s: 30}
nodes:
  - id: demos
    operator: demo.tracks
    machine: capture
    config: {episodes: 16, frames: 150, noise_m: 0.004, outlier_rate: 0.03, seed: 7}
  - id: smooth
    operator: demo.smooth
    machine: robot
    inputs:
      tracks: demos/tracks
  - id: report
    operator: demo.report
    machine: robot
    config: {out: ../out/laptop-report.json}
    inputs:
      observed: demos/tracks
      smoothed: {from: smooth/tracks, queue: 8}
