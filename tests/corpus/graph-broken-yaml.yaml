name: g
nodes:
  - {id: src, operator: bench.source, config: {size: 8, count: [1, 2}
