"""MAVLink bridge: plans to timed mission items and beamformer tables, and the protocols
that move them to vehicles (docs/mavlink.md).

Layering: imports :mod:`planner`, never :mod:`sim`.  Modules:

- :mod:`.dialect` -- the a2g-isac MAVLink 2 dialect (XML + mavgen cache), codec helpers
- :mod:`.geodesy` -- local ENU <-> WGS-84 around the mission origin (pymap3d)
- :mod:`.items`, :mod:`.mission_encoding` -- MissionItem values; Plan -> timed items and back
- :mod:`.transfer_results`, :mod:`.transfer_kinds` -- what the transfer machines share: results,
  outputs, events, timeouts; how each service spells its messages
- :mod:`.transfer_client`, :mod:`.transfer_server` -- sans-IO transfer machines (GCS, vehicle)
- :mod:`.mission_server` -- the mission service's vehicle side; :mod:`.mission_protocol` re-exports all
- :mod:`.beam_table` -- beamformer-table entries, CRC32 and its transfer service
- :mod:`.mission`, :mod:`.command` -- GCS-side service results and errors
- :mod:`.vehicle_side` -- everything an (emulated) vehicle needs, in one object
- :mod:`.signing` -- MAVLink 2 signing keys and policy; :mod:`.signing_check`, :mod:`.signing_state` --
  the signature-first check and its persisted stream timestamps
- :mod:`.link` -- the only module with sockets and a clock: UDP/TCP links, the GCS loop
- :mod:`.files` -- QGroundControl .plan and QGC WPL 110 export / WPL import; :mod:`.fence` -- the
  geofence as fence items and parameters
- :mod:`.preflight` -- the pre-flight gate's home request (the checks are :mod:`planner.safety`)
- :mod:`.uploader` -- upload + verify of a whole plan to both vehicles (fence, table, mission; pairs)
- :mod:`.cli` -- the ``upload`` and ``export`` subcommands
"""
