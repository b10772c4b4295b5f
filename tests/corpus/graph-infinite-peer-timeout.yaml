name: g
transport: zenoh
zenoh: {namespace: psi/c, peer_timeout_s: .inf}
nodes:
  - {id: src, operator: bench.source, config: {size: 8, count: 1}}
