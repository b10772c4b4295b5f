# expect: 9:17 unknown node `demo`
# expect: 10:17 has no output `track`
name: wiring
nodes:
  - {id: demos, operator: demo.tracks}
  - id: report
    operator: demo.report
    inputs:
      observed: demo/tracks
      smoothed: demos/track
