# expect: 9:22 type mismatch
name: types
nodes:
  - id: noise
    operator: bench.source
    config: {size: 64, count: 10}
  - id: smooth
    operator: demo.smooth
    inputs: {tracks: noise/out}
