# The composed drive: speed_controller and drive_bridge in one drive_stack process,
# connected intra-process (docs/drive_stack.md), in namespace `namespace`.
#   ros2 launch pmsm_control drive_stack.launch.yaml channel:=can0 realtime_priority:=50
launch:
- arg: {name: interface, default: socketcan, description: python-can interface of the bridge}
- arg: {name: channel, default: can0, description: 'CAN channel: can0, vcan0, ...'}
- arg: {name: node_id, default: '0', description: "CAN node ID of the drive, 0..7"}
- arg: {name: namespace, default: '', description: "the axis's namespace"}
- arg: {name: params_file, default: $(find-pkg-share pmsm_control)/config/drive_axis.yaml, description: parameters of drive_bridge and speed_controller (node keys /**/NAME)}
- arg: {name: realtime_priority, default: '0', description: 'SCHED_FIFO priority of the CAN reader, which runs the controller (1..99, needs CAP_SYS_NICE); 0: normal scheduling'}
- node:
    pkg: pmsm_control
    exec: drive_stack
    namespace: $(var namespace)
    args: --nodes speed_controller,drive_bridge
    param:
    - {from: $(var params_file)}
    - {name: interface, value: $(var interface)}
    - {name: channel, value: $(var channel)}
    - {name: node_id, value: $(var node_id)}
    - {name: realtime_priority, value: $(var realtime_priority)}
