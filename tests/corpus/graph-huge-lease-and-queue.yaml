name: g
transport: zenoh
zenoh: {namespace: psi/c}
nodes:
  - {id: src, operator: bench.source, machine: a, config: {size: 8, count: 1}}
  - {id: sink, operator: bench.sink, machine: b, workers: 2, lease_s: 1e300, config: {slot: s}, inputs: {in: {from: src/out, queue: 9223372036854775807}}}
