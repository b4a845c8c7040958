/* pfpa_rig.ino -- Arduino MEGA 2560 firmware for the PFPA (McKibben muscle) rig.
 *
 * Open this folder in the Arduino IDE, select "Arduino Mega or Mega 2560" and upload.
 * Everything lives in the .cpp files beside this sketch:
 *   pfpa_control.*   the 1 kHz algorithm (estimator, reference, SMC/PIDSMC/PID, filter)
 *   pfpa_protocol.*  frames, CRC-16, streaming decoder; protocol_gen.h is generated from
 *                    pfpa_blocks/rig/protocol/
 *   pfpa_rig_hw.cpp  timers, ADC, PWM, UART, the control interrupt, safety
 * The host talks to it at 1,000,000 baud (see docs/protocol.md); the Serial Monitor is
 * not useful: the protocol is binary. Do not use Serial in this sketch: the firmware has
 * its own interrupt-driven USART0 driver.
 */
#include "pfpa_rig_hw.h"

void setup() {
    pfpa_setup();
}

void loop() {
    pfpa_loop();
}
