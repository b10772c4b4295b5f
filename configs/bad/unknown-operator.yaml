# expect: 6:15 unknown operator `demo.smoth`
name: unknown-op
nodes:
  - {id: demos, operator: demo.tracks}
  - id: smooth
    operator: demo.smoth
    inputs: {tracks: demos/tracks}
