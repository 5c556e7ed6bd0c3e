"""
A governor PLC on the bench over Modbus TCP: the pure parts (no rclpy).

- :mod:`.codec`: a value to and from Modbus registers (int16 / uint16 with scale and offset,
  float32 with its word order);
- :mod:`.regmap`: the register-map file (addresses, function codes, encodings of frequency,
  GV position, runner angle, power and the setpoint; per-product enable flags), parsed and
  checked;
- :mod:`.link`: the bench's side as Modbus client: one exchange per tick (write the inputs,
  read the setpoint), timed;
- :mod:`.pi_droop` and :mod:`.softplc`: a soft PLC (a Modbus TCP server running a PI-droop on
  its own 100 Hz scan) for tests and for users without hardware (``kaplan-fcr soft-plc``).

The node that puts a PLC into the graph is :mod:`kaplan_fcr_ros.ros.modbus_bridge`;
docs/plc.md says how to wire a real PLC.
"""
