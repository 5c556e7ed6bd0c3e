# Register map of a governor PLC laid out as many are in the field (docs/plc.md): written
# 1-based (address 1 is protocol address 0), the frequency as uint32 in mHz and the power as
# int32 in kW (double words, low word first), a control word the bench writes every tick
# (remote-mode request, a watchdog bit it toggles, the enables) and a status word it reads
# (remote mode confirmed, a fault, the FCR-D performance modes), the tick number echoed back
# by the scan that used it, and a PLC that takes at most 8 registers per request.
# `kaplan-fcr soft-plc --map config/plc/control_word_map.yaml --port 5021` serves it.
schema: 1
port: 5021
unit_id: 3
address_base: 1
max_registers_per_request: 8
handshake_timeout_s: 2
signals:
  frequency:    {function: 16, address: 1, type: uint32, scale: 0.001, word_order: little}  # mHz
  power:        {function: 16, address: 3, type: int32, scale: 0.001, word_order: little}   # kW
  gv_position:  {function: 16, address: 5, type: uint16, scale: 0.0001}   # pu
  tick:         {function: 16, address: 6, type: uint16}                  # the tick's number
  control:                                                               # the bench's word
    function: 16
    address: 7
    type: bits
    bits: {remote: 0, watchdog: 1, fcr-n: 2, fcr-d-up: 3, fcr-d-down: 4}
  gv_setpoint:  {function: 3, address: 201, type: int32, scale: 0.000001, word_order: little}  # pu
  tick_echo:    {function: 3, address: 203, type: uint16}   # the tick the setpoint is for
  heartbeat:    {function: 3, address: 204, type: uint32, word_order: little}  # scan counter
  status:
    function: 3
    address: 206
    type: bits
    bits: {remote: 0, fault: 1, performance_up: 4, performance_down: 5}
setup:
  load_gv:      {function: 16, address: 21, type: float32}   # initial GV opening, pu
  droop_fcr_n:  {function: 16, address: 23, type: float32}   # FCR-N droop, pu
  droop_fcr_d_up:   {function: 16, address: 25, type: float32}
  droop_fcr_d_down: {function: 16, address: 27, type: float32}
