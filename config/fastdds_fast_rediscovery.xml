<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant profile for a system whose nodes are restarted: a dead
     participant is dropped after 3 s instead of Fast DDS's default 20 s.

     Measured (docs/soak.md "Restarts and discovery"): after a SIGKILLed drive_bridge
     was started again, speed_controller's /drive/command writer reached the new
     bridge's reader only once the killed bridge's participant had expired, up to the
     default lease of 20 s, while /drive/state flowed the other way within 1-3 s: the
     bridge refused ~/clear_faults ("no valid /drive/command") all that time. With this
     profile the killed participant is gone after 2-3 s, 20 s without
     (benchmarks/bench_rediscovery.py).

     Cost: every participant announces itself every 0.25 s (one small loopback
     datagram or shared-memory message per participant and period); a participant
     that cannot announce itself for 3 s (a process stopped that long) is dropped
     and rediscovered when it runs again. `soak` uses this file for every process it
     starts unless FASTRTPS_DEFAULT_PROFILES_FILE is set; on a robot set it the same
     way:  export FASTRTPS_DEFAULT_PROFILES_FILE=<this file> -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="fast_rediscovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>3</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
