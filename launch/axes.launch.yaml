# Two simulated axes on one CAN channel: sim.launch.yaml in /axis0 (node ID 0) and
# /axis1 (node ID 1), each recording into record_dir/axisI.
#   ros2 launch pmsm_control axes.launch.yaml channel:=vcan0 record_dir:=runs/two
launch:
- arg: {name: interface, default: socketcan, description: python-can interface of every node}
- arg: {name: channel, default: vcan0, description: the one CAN channel of both axes}
- arg: {name: params_file, default: $(find-pkg-share pmsm_control)/config/sim_axis.yaml, description: parameters of every axis's nodes (node keys /**/NAME)}
- arg: {name: record_dir, default: runs/axes, description: "the bags go to record_dir/axis0 and record_dir/axis1"}
- group:
    scoped: true
    children:
    - include:
        file: $(find-pkg-share pmsm_control)/launch/sim.launch.yaml
        arg:
        - {name: namespace, value: axis0}
        - {name: node_id, value: '0'}
        - {name: interface, value: $(var interface)}
        - {name: channel, value: $(var channel)}
        - {name: params_file, value: $(var params_file)}
        - {name: record_dir, value: $(var record_dir)/axis0}
- group:
    scoped: true
    children:
    - include:
        file: $(find-pkg-share pmsm_control)/launch/sim.launch.yaml
        arg:
        - {name: namespace, value: axis1}
        - {name: node_id, value: '1'}
        - {name: interface, value: $(var interface)}
        - {name: channel, value: $(var channel)}
        - {name: params_file, value: $(var params_file)}
        - {name: record_dir, value: $(var record_dir)/axis1}
