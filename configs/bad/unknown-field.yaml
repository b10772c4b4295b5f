# expect: 7:5 unknown field `worker`
# expect: 10:5 unknown field `input`
name: typos
nodes:
  - id: demos
    operator: demo.tracks
    worker: 2
  - id: smooth
    operator: demo.smooth
    input: {tracks: demos/tracks}
