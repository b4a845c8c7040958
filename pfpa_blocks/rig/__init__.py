"""The rig: the binary serial protocol of the Arduino MEGA 2560 firmware
(:mod:`pfpa_blocks.rig.protocol`) and, later, the host-side rig interfaces."""
