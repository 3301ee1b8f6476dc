# One simulated axis on one CAN channel: motor_sim (the inverter), drive_bridge,
# speed_controller and mcap_recorder, in namespace `namespace` with CAN node ID `node_id`.
#   ros2 launch pmsm_control sim.launch.yaml                       # vcan0, root namespace
#   ros2 launch pmsm_control sim.launch.yaml namespace:=axis1 node_id:=1 record_dir:=runs/a1
# closed_loop --transport remote starts its processes from this file (README "Launch files").
launch:
- arg: {name: interface, default: socketcan, description: python-can interface of motor_sim and drive_bridge}
- arg: {name: channel, default: vcan0, description: 'CAN channel: vcan0, can0, ws://127.0.0.1:PORT/ (remote)'}
- arg: {name: node_id, default: '0', description: 'CAN node ID of this axis, 0..7 (frame IDs: DBC + 2 x node_id)'}
- arg: {name: namespace, default: '', description: "the axis's namespace (every topic and service in it)"}
- arg: {name: params_file, default: $(find-pkg-share pmsm_control)/config/sim_axis.yaml, description: parameters of the four nodes (node keys /**/NAME match any namespace)}
- arg: {name: record_dir, default: runs/sim, description: "the recorder's bag directory (must not exist yet)"}
- node:
    pkg: pmsm_control
    exec: motor_sim
    name: motor_sim
    namespace: $(var namespace)
    param:
    - {from: $(var params_file)}
    - {name: interface, value: $(var interface)}
    - {name: channel, value: $(var channel)}
    - {name: node_id, value: $(var node_id)}
- node:
    pkg: pmsm_control
    exec: drive_bridge
    name: drive_bridge
    namespace: $(var namespace)
    param:
    - {from: $(var params_file)}
    - {name: interface, value: $(var interface)}
    - {name: channel, value: $(var channel)}
    - {name: node_id, value: $(var node_id)}
- node:
    pkg: pmsm_control
    exec: speed_controller
    name: speed_controller
    namespace: $(var namespace)
    param:
    - {from: $(var params_file)}
- node:
    pkg: pmsm_control
    exec: mcap_recorder
    name: mcap_recorder
    namespace: $(var namespace)
    param:
    - {from: $(var params_file)}
    - {name: output, value: $(var record_dir)}
