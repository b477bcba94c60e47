<?xml version="1.0"?>
<!--
  a2g-isac MAVLink dialect: everything in common.xml plus the beamformer-table service.

  Message ids 10650000-10650009 are a private block far above every allocated range
  (the highest allocation in mavlink/mavlink all.xml is 60099; ids are 24-bit, max 16777215).
  They never collide with 0-255, so MAVLink 1 cannot carry them: this dialect is MAVLink 2 only.

  Transfer discipline (docs/mavlink.md, "Beamformer tables"): it is the mission protocol's.
  Upload:   GCS A2G_BEAM_TABLE_COUNT -> vehicle A2G_BEAM_TABLE_REQUEST(seq) -> GCS A2G_BEAM_TABLE_ENTRY(seq)
            ... -> vehicle A2G_BEAM_TABLE_ACK(result, crc32 of the stored table).
  Download: GCS A2G_BEAM_TABLE_REQUEST_LIST -> vehicle A2G_BEAM_TABLE_COUNT(count, crc32) -> GCS pulls each
            entry -> GCS A2G_BEAM_TABLE_ACK(result, crc32 it computed).
  Clear:    GCS A2G_BEAM_TABLE_CLEAR_ALL -> vehicle A2G_BEAM_TABLE_ACK.
  Result codes are MAV_MISSION_RESULT; timeouts and retries are the mission protocol's.

  Payload component (docs/mavlink.md, "Payload component"): the component that owns the antenna array
  (MAV_COMP_ID_ONBOARD_COMPUTER 191 by default) holds the table and applies slot n while the autopilot's
  boot clock t satisfies t0 + (n-1) dt < t <= t0 + n dt.
  Schedule: GCS A2G_BEAM_SCHEDULE(plan_id, t0_us, slot_us, n_slots) -> payload A2G_BEAM_STATUS(result) at once
            (and A2G_BEAM_STATUS at 1 Hz); plan_id 0 cancels.

  Changing a base field changes CRC_EXTRA and breaks compatibility; add fields only as extensions.
-->
<mavlink>
  <include>common.xml</include>
  <enums>
    <enum name="A2G_BEAM_ROLE">
      <description>What a beamformer-table entry's weight vector is for.</description>
      <entry value="0" name="A2G_BEAM_ROLE_INFORMATION">
        <description>Alice's information beam w_a[n] (the rank-one transmitted beam of W_a).</description>
      </entry>
      <entry value="1" name="A2G_BEAM_ROLE_JAMMING">
        <description>Jack's artificial-noise (jamming) beam w_j[n].</description>
      </entry>
      <entry value="2" name="A2G_BEAM_ROLE_SENSING">
        <description>One of Alice's M_s sensing beams: sqrt(lambda_k) p_k of the sensing covariance R_r[n], k = beam.</description>
      </entry>
    </enum>
    <enum name="A2G_BEAM_STATUS_FLAGS" bitmask="true">
      <description>Bits of A2G_BEAM_STATUS.flags.</description>
      <entry value="1" name="A2G_BEAM_STATUS_CLOCK_SYNCED">
        <description>The payload knows the autopilot's boot clock (TIMESYNC with it, or in-process).</description>
      </entry>
      <entry value="2" name="A2G_BEAM_STATUS_TABLE_PRESENT">
        <description>The payload holds a beamformer table.</description>
      </entry>
      <entry value="4" name="A2G_BEAM_STATUS_SCHEDULE_ACTIVE">
        <description>A schedule is accepted and not yet over (the autopilot's clock is at most t0 + N dt).</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="10650000" name="A2G_BEAM_TABLE_COUNT">
      <description>Number of entries of a beamformer table. Sent by the GCS to start an upload (the vehicle then requests every entry) and by the vehicle in answer to A2G_BEAM_TABLE_REQUEST_LIST.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint16_t" name="count">Number of entries (0 on upload clears the table).</field>
      <field type="uint32_t" name="crc32">CRC32 of the whole table (docs/mavlink.md); the sender's value. On upload the vehicle rejects a table whose CRC differs (MAV_MISSION_ERROR); 0 = not checked.</field>
      <field type="uint16_t" name="n_slots">Number of mission slots N the table covers (informational).</field>
      <field type="uint32_t" name="slot_us" units="us">Slot length dt (informational; 0 = unknown).</field>
      <extensions/>
      <field type="uint32_t" name="mission_crc32">CRC32 of the mission (MAV_MISSION_TYPE_MISSION, as the mission protocol's checksum) this table belongs to. On upload, a vehicle that holds another mission stages the table and makes mission and table current together when that mission arrives (a mission that does not match drops the staged table, and a current table of another mission is dropped with its mission); 0 = not paired (the table is current at once).</field>
      <field type="uint32_t" name="plan_id">Identifier of the plan the pair (mission + table) belongs to, the same on every vehicle of the plan (docs/mavlink.md, "Consistent pairs"); 0 = none. On download: the id of the current table.</field>
    </message>
    <message id="10650001" name="A2G_BEAM_TABLE_REQUEST_LIST">
      <description>Request the vehicle's beamformer table (download). The vehicle answers with A2G_BEAM_TABLE_COUNT.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
    </message>
    <message id="10650002" name="A2G_BEAM_TABLE_REQUEST">
      <description>Request one table entry by sequence number (vehicle during upload, GCS during download). Repeated requests are answered again.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint16_t" name="seq">Sequence number of the requested entry, 0..count-1.</field>
    </message>
    <message id="10650003" name="A2G_BEAM_TABLE_ENTRY">
      <description>One beamformer-table entry: the complex weight vector of one beam in one slot. Arrays hold up to 16 antennas, so one entry always carries a whole beam; elements at and beyond n_antennas are 0.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint16_t" name="seq">Sequence number of this entry, 0..count-1.</field>
      <field type="uint16_t" name="slot">Mission slot n = 1..N (slot n is flown at t0 + n*dt).</field>
      <field type="uint8_t" name="role" enum="A2G_BEAM_ROLE">What the beam is for.</field>
      <field type="uint8_t" name="beam">Index of the beam within its role in this slot (sensing beam k, strongest first; 0 otherwise).</field>
      <field type="uint8_t" name="target">Sensing target index k (0-based) the slot serves; 255 = none (SC slot).</field>
      <field type="uint8_t" name="n_antennas">Number of antennas M of the array, 1..16.</field>
      <field type="float[16]" name="re" units="sqrt(W)">Real parts of the M weights, element 0 first.</field>
      <field type="float[16]" name="im" units="sqrt(W)">Imaginary parts of the M weights, element 0 first.</field>
    </message>
    <message id="10650004" name="A2G_BEAM_TABLE_ACK">
      <description>Final acknowledgement of a table transfer or clear: vehicle to GCS after upload/clear, GCS to vehicle after download.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
      <field type="uint8_t" name="result" enum="MAV_MISSION_RESULT">Result of the transfer.</field>
      <field type="uint16_t" name="count">Number of entries the sender now holds (upload) or received (download).</field>
      <field type="uint32_t" name="crc32">CRC32 of the whole table as the sender holds it (0 if none).</field>
    </message>
    <message id="10650005" name="A2G_BEAM_TABLE_CLEAR_ALL">
      <description>Delete the vehicle's beamformer table. Answered with A2G_BEAM_TABLE_ACK.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID.</field>
    </message>
    <message id="10650006" name="A2G_BEAM_SCHEDULE">
      <description>Start (or cancel) the slot clock of a payload's beamformer table: from t0_us on the autopilot's boot clock, the payload applies slot n while t0_us + (n-1)*slot_us &lt; t &lt;= t0_us + n*slot_us (n = 1..n_slots), no beam before and after. Answered at once with A2G_BEAM_STATUS (result = MAV_RESULT). plan_id, slot_us and n_slots must equal the current table's, or the schedule is denied; it is temporarily rejected while the payload has no clock sync with its autopilot.</description>
      <field type="uint8_t" name="target_system">System ID.</field>
      <field type="uint8_t" name="target_component">Component ID (the payload's, e.g. MAV_COMP_ID_ONBOARD_COMPUTER).</field>
      <field type="uint32_t" name="plan_id">Plan id of the payload's current table (A2G_BEAM_TABLE_COUNT.plan_id); 0 = cancel the schedule.</field>
      <field type="uint64_t" name="t0_us" units="us">Autopilot boot time at which the slot clock starts (slot 1 begins just after it).</field>
      <field type="uint32_t" name="slot_us" units="us">Slot length dt; must equal the table's.</field>
      <field type="uint16_t" name="n_slots">Number of slots N; must equal the table's.</field>
    </message>
    <message id="10650007" name="A2G_BEAM_STATUS">
      <description>State of a payload's beamformer: sent at 1 Hz and at once in reply to every A2G_BEAM_SCHEDULE.</description>
      <field type="uint32_t" name="plan_id">Plan id of the current table (0 = none).</field>
      <field type="uint64_t" name="t0_us" units="us">Start of the accepted schedule on the autopilot's boot clock (0 = none).</field>
      <field type="uint64_t" name="autopilot_time_us" units="us">The payload's estimate of the autopilot's boot clock when this message was sent (0 = unknown).</field>
      <field type="int16_t" name="slot">Slot applied now (1..N; -1 = none).</field>
      <field type="uint8_t" name="result" enum="MAV_RESULT">Result of the last A2G_BEAM_SCHEDULE: ACCEPTED; DENIED when plan_id, slot_us or n_slots do not match the table (the reason goes out as STATUSTEXT just before); TEMPORARILY_REJECTED while the payload has no clock sync with its autopilot.</field>
      <field type="uint32_t" name="clock_rtt_us" units="us">Round trip of the payload's best TIMESYNC sample with its autopilot (0 = none, or the clock is taken in-process).</field>
      <field type="uint8_t" name="flags" enum="A2G_BEAM_STATUS_FLAGS" display="bitmask">Bit 0: clock synced with the autopilot; bit 1: a table is present; bit 2: a schedule is active (accepted and not yet over).</field>
    </message>
  </messages>
</mavlink>
