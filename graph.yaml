# The default graph. Until the simulator drivers land it runs a demo source and sink that show data
# flowing; `rowpilot check graph.yaml` validates it, `rowpilot launch graph.yaml` runs it.
namespace: rover/1
clock: wall
bus:
  hub: tcp/127.0.0.1:7447      # the launcher listens here; nodes and tools connect here
  multicast_scouting: false    # fails silently in containers and on a rover without Wi-Fi
  shared_memory: true
nodes:
  - name: source
    run: rowpilot.drivers.demo.source
    params: {rate_hz: 10}
    outputs: [count]
  - name: sink
    run: rowpilot.drivers.demo.sink
    inputs: {count: count}
    params: {every: 10}
