# The live view wired for docs/foxglove/live.json: paste this node under `nodes:` in graph.yaml (the
# test tests/recorder/test_foxglove_layouts.py launches exactly this). Outside the secure profile you
# may add `cmd: steer/cmd` (/steer/cmd.steer_angle_rad, the commanded steering).
- name: live
  run: rowpilot.drivers.live
  params: {port: 8765, max_width_px: 640, image_every: 2}
  inputs:
    rgb: camera/rgb
    rows: rows
    bolls: bolls
    fix: gnss/fix
    state: state
    status: steer/status
    health_camera: {key: node/camera/health, type: Health}
    health_front_camera: {key: node/front_camera/health, type: Health}
    health_gnss: {key: node/gnss/health, type: Health}
    health_fuser: {key: node/fuser/health, type: Health}
    health_rows: {key: node/rows/health, type: Health}
    health_bolls: {key: node/bolls/health, type: Health}
    health_edge: {key: node/edge/health, type: Health}
    health_headland: {key: node/headland/health, type: Health}
    health_pilot: {key: node/pilot/health, type: Health}
    health_steer: {key: node/steer/health, type: Health}
    health_recorder: {key: node/recorder/health, type: Health}
