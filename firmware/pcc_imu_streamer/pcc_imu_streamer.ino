// pcc_imu_streamer: reads n BNO055 IMUs and streams pcc-imu-frame/1 frames (../FRAME.md).
//
// Two BNO055 on one I2C bus at 0x28 and 0x29; more through a TCA9548A multiplexer (0x70), one
// or two IMUs per mux channel. Fused mode (NDOF: on-chip fusion, quaternions) or raw mode (AMG:
// gyro, accelerometer and magnetometer too; the host runs the Mahony filter). Only Wire.h is
// used, with the BNO055 registers from its datasheet, so the bytes are exactly what FRAME.md says;
// the reads and the encoder are in frame.h, which tests/test_firmware.py builds on the host.
//
// Serial commands (one byte): 'f' fused mode, 'r' raw mode. Baud rate below; the frame rate is
// FRAME_PERIOD_US (the BNO055 fuses at 100 Hz).

#include <Wire.h>

#include "frame.h"  // the I2C reads and the frame encoder, shared with the host test

// ---- configuration -------------------------------------------------------------------------
#define BAUD 115200
#define FRAME_PERIOD_US 10000UL  // 100 Hz

// Seed robot: two IMUs on one bus. For more, e.g. {0, 0x28}, {0, 0x29}, {1, 0x28}, ...
const ImuSlot IMUS[] = {{-1, 0x28}, {-1, 0x29}};
const uint8_t N_IMUS = sizeof(IMUS) / sizeof(IMUS[0]);
static_assert(N_IMUS >= 1 && N_IMUS <= MAX_IMUS, "FRAME.md allows 1..16 IMUs per frame");

bool raw_mode = false;
uint16_t seq = 0;
unsigned long next_frame = 0;
uint8_t frame[FRAME_BUFFER_BYTES];

void set_mode(uint8_t mode) {
  for (uint8_t i = 0; i < N_IMUS; i++) {
    write_reg(IMUS[i], REG_OPR_MODE, MODE_CONFIG);
    delay(25);
    // m/s^2, dps, degrees, Celsius, Android orientation: the units FRAME.md states.
    write_reg(IMUS[i], REG_UNIT_SEL, 0x00);
    write_reg(IMUS[i], REG_OPR_MODE, mode);
    delay(20);
  }
}

void setup() {
  Serial.begin(BAUD);
  Wire.begin();
  Wire.setClock(400000);
  delay(700);  // BNO055 boot time
  set_mode(MODE_NDOF);
  next_frame = micros();
}

void loop() {
  if (Serial.available()) {
    int c = Serial.read();
    if (c == 'r' && !raw_mode) { raw_mode = true; set_mode(MODE_AMG); }
    if (c == 'f' && raw_mode) { raw_mode = false; set_mode(MODE_NDOF); }
  }
  unsigned long now = micros();
  if ((long)(now - next_frame) < 0) return;
  next_frame += FRAME_PERIOD_US;

  uint16_t k = build_frame(frame, IMUS, N_IMUS, raw_mode, seq, now);
  Serial.write(frame, k);
  seq++;
}
