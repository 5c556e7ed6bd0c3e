# Register map of a governor PLC for `kaplan-fcr launch --governor modbus --map FILE` and
# `kaplan-fcr soft-plc --map FILE` (docs/plc.md explains every key).
# Addresses are 0-based protocol addresses: holding register 40001 of a PLC manual is
# address 0 with function 3 or 16. The bench writes the values under `signals` every tick
# with the function given (16: write multiple registers) and reads gv_setpoint and heartbeat
# (function 3: read holding registers). Adjacent entries with the same function go out as one
# request: this map costs two requests a tick (one write of 8 registers, one read of 3).
schema: 1
port: 5020        # the PLC's Modbus TCP port (a PLC's usual one is 502)
unit_id: 1
signals:
  frequency:    {function: 16, address: 0, type: float32, word_order: big}     # Hz
  power:        {function: 16, address: 2, type: float32, word_order: little}  # MW
  gv_position:  {function: 16, address: 4, type: int16, scale: 0.0001}         # pu
  runner_angle: {function: 16, address: 5, type: int16, scale: 0.0001}         # pu
  gv_setpoint:  {function: 3, address: 100, type: float32, word_order: big}    # pu
  heartbeat:    {function: 3, address: 102, type: uint16}    # scan counter, must keep moving
setup:            # written once before the first tick, from the run's operating point
  load_gv:     {function: 16, address: 10, type: float32}   # initial GV opening, pu
  droop_fcr_n: {function: 16, address: 12, type: float32}   # FCR-N droop, pu (0.04 = 4 %)
enable:           # per-product enable flags (coils), written once: on = the product is tested
  fcr-n:      {function: 5, address: 0}
  fcr-d-up:   {function: 5, address: 1}
  fcr-d-down: {function: 5, address: 2}
