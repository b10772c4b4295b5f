# expect: 7:24 invalid config for node `demos` (`demo.tracks`)
# expect: 11:7 unknown field `gate`
name: config
nodes:
  - id: demos
    operator: demo.tracks
    config: {episodes: many}
  - id: smooth
    operator: demo.smooth
    config:
      gate: 3
    inputs: {tracks: demos/tracks}
