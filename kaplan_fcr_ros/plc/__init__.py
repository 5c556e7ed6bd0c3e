"""
A governor PLC on the bench over Modbus TCP: the pure parts (no rclpy).

- :mod:`.codec`: a value to and from Modbus registers (16- and 32-bit integers with scale
  and offset, float32, in their word order; words of named bits);
- :mod:`.regmap`: the register-map file (addresses and their base, function codes, encodings
  of frequency, GV position, runner angle, power, the setpoint, the tick and its echo, the
  control and status words; set-up values and enable flags), parsed and checked;
- :mod:`.link`: the bench's side as Modbus client: the remote-mode handshake, one exchange
  per tick (write the inputs, read the setpoint and the status), timed;
- :mod:`.pi_droop` and :mod:`.softplc`: a soft PLC (a Modbus TCP server running a PI-droop on
  its own 100 Hz scan) for tests and for users without hardware (``kaplan-fcr soft-plc``).

The node that puts a PLC into the graph is :mod:`kaplan_fcr_ros.ros.modbus_bridge`;
docs/plc.md says how to wire a real PLC.
"""
