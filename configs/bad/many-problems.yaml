# Every problem in this file is reported at once.
# expect: 11:5 unknown field `machin`
# expect: 13:15 unknown operator `demo.smoothe`
# expect: 15:9 duplicate node id `demos`
# expect: 19:5 input `smoothed` of `demo.report` is not wired
# expect: 20:17 unknown node `nowhere`
name: many
nodes:
  - id: demos
    operator: demo.tracks
    machin: laptop
  - id: smooth
    operator: demo.smoothe
    inputs: {tracks: demos/tracks}
  - id: demos
    operator: demo.tracks
  - id: report
    operator: demo.report
    inputs:
      observed: nowhere/tracks
