# expect: 5:10 duplicate node id `demos`
name: dup
nodes:
  - {id: demos, operator: demo.tracks}
  - {id: demos, operator: demo.tracks, config: {seed: 2}}
