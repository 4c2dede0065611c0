<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of every ipc_lmi process (ipc_lmi/dds.py sets FASTRTPS_DEFAULT_PROFILES_FILE
  to this file unless the environment already names a profile). Why: docs/recording.md,
  "Transport: loopback UDP, not shared memory".

  - User data arrives on UDP 127.0.0.1 only. With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
    rmw_fastrtps also registers a shared-memory transport, and a writer that pushes a sample
    into a reader's shared-memory port takes that port's inter-process mutex: a reader process
    stopped or descheduled while it holds the mutex (a recorder under SIGSTOP, a busy machine)
    blocks the writer, and with it the control loop, for as long (measured: the lockstep loop
    froze in 7 of 200 recorder stops of 0.25 s). Announcing only a loopback UDP locator makes
    every writer send to our readers with sendto(), which never waits for the reader.
  - Reliable writers send a heartbeat every 50 ms (Fast DDS default: 3 s), so that samples a
    stalled reader lost from its socket buffer are repaired within a fraction of a second
    from the writer's history instead of seconds later.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="ipc_lmi_participant" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4>
            <address>127.0.0.1</address>
          </udpv4>
        </locator>
      </defaultUnicastLocatorList>
    </rtps>
  </participant>
  <data_writer profile_name="ipc_lmi_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
