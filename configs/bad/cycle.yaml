# expect: 5:9 cycle
name: loop
nodes:
  - {id: demos, operator: demo.tracks}
  - id: a
    operator: demo.smooth
    inputs: {tracks: b/tracks}
  - id: b
    operator: demo.smooth
    inputs: {tracks: a/tracks}
