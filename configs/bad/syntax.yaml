# expect: 7:7 YAML syntax error
name: broken
nodes:
  - id: demos
    operator: demo.tracks
    config: {episodes: 3
  - id: report
