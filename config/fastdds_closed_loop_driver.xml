<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of closed_loop's own scenario driver (not of the nodes it starts).

     In lockstep, closed_loop holds the simulated clock before each breakpoint of the
     scenario until the new /speed_ref or /load_torque is acknowledged by every
     subscriber (Publisher.wait_for_all_acked). A reliable reader acknowledges when the
     writer's heartbeat asks it to, and Fast DDS's default heartbeat period is 3 s:
     each breakpoint cost 3 s of wall time (measured: 3000 ms per acknowledgement;
     10 ms with this profile). rmw_fastrtps takes this default profile and then applies
     the ROS QoS of each publisher on top, so only the heartbeat period changes. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <publisher profile_name="closed_loop_driver" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>5000000</nanosec></heartbeatPeriod>
    </times>
  </publisher>
</profiles>
