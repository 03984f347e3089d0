<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profiles of every process of the ABS stack (scripts/env.sh exports this file as
  FASTRTPS_DEFAULT_PROFILES_FILE).  ROS QoS still sets history, depth, reliability and
  durability; this file only sets what ROS has no QoS for.

  heartbeatPeriod: a reliable writer announces what it holds every 20 ms instead of Fast DDS's
  3 s, so a sample a reader missed (its shared-memory port queue full for a moment) is asked for
  and resent while the writer still keeps it (the last 1000 samples, under a second of a run) and
  before a node that has ended stops waiting for acknowledgements (2 s).  With the 3 s default, a
  run shorter than the first heartbeat loses every sample a reader missed (docs/performance.md).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="abs_stack_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
