# A real drive: drive_bridge as a lifecycle node (launch configures and activates it)
# and speed_controller, on one CAN channel, in namespace `namespace`.
#   ros2 launch pmsm_control drive.launch.yaml channel:=can0
#   ros2 launch pmsm_control drive.launch.yaml channel:=can0 namespace:=axis1 node_id:=1
launch:
- arg: {name: interface, default: socketcan, description: python-can interface of the bridge}
- arg: {name: channel, default: can0, description: 'CAN channel: can0, vcan0, ...'}
- arg: {name: node_id, default: '0', description: "CAN node ID of the drive, 0..7 (frame IDs: DBC + 2 x node_id)"}
- arg: {name: namespace, default: '', description: "the axis's namespace"}
- arg: {name: params_file, default: $(find-pkg-share pmsm_control)/config/drive_axis.yaml, description: parameters of drive_bridge and speed_controller (node keys /**/NAME)}
- lifecycle_node:
    pkg: pmsm_control
    exec: drive_bridge
    name: drive_bridge
    namespace: $(var namespace)
    autostart: true
    param:
    - {from: $(var params_file)}
    - {name: autostart, value: 'false'}       # launch drives the transitions, not the node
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
