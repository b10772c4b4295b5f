# The dataflow demo, in one process: synthetic noisy object tracks → smoothing (a work pool of
# two) → a report of the tracking error before and after. `psi run configs/tracks.yaml`
name: psi-tracks
transport: inproc
nodes:
  - id: demos
    operator: demo.tracks
    config: {episodes: 16, frames: 150, noise_m: 0.004, outlier_rate: 0.03, seed: 7}
  - id: smooth
    operator: demo.smooth
    workers: 2
    inputs:
      tracks: demos/tracks
  - id: report
    operator: demo.report
    config: {out: ../out/laptop-report.json}
    inputs:
      observed: demos/tracks
      smoothed: {from: smooth/tracks, queue: 8}
