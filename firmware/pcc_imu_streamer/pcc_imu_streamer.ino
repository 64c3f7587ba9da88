// pcc_imu_streamer: reads n BNO055 IMUs and streams pcc-imu-frame/1 frames (../FRAME.md).
//
// Two BNO055 on one I2C bus at 0x28 and 0x29; more through a TCA9548A multiplexer (0x70), one
// or two IMUs per mux channel. Fused mode (NDOF: on-chip fusion, quaternions) or raw mode (AMG:
// gyro, accelerometer and magnetometer too; the host runs the Mahony filter). Only Wire.h is
// used, with the BNO055 registers from its datasheet, so the bytes are exactly what FRAME.md says.
//
// Serial commands (one byte): 'f' fused mode, 'r' raw mode. Baud rate below; the frame rate is
// FRAME_PERIOD_US (the BNO055 fuses at 100 Hz).

#include <Wire.h>

// ---- configuration -------------------------------------------------------------------------
#define BAUD 115200
#define FRAME_PERIOD_US 10000UL  // 100 Hz
#define MUX_ADDR 0x70

struct ImuSlot {
  int8_t mux_channel;  // -1: on the main bus, else TCA9548A channel 0..7
  uint8_t address;     // 0x28 (ADR low) or 0x29 (ADR high)
};

// Seed robot: two IMUs on one bus. For more, e.g. {0, 0x28}, {0, 0x29}, {1, 0x28}, ...
const ImuSlot IMUS[] = {{-1, 0x28}, {-1, 0x29}};
const uint8_t N_IMUS = sizeof(IMUS) / sizeof(IMUS[0]);

// ---- BNO055 registers (datasheet section 4.3) ----------------------------------------------
const uint8_t REG_CHIP_ID = 0x00;
const uint8_t REG_ACC_DATA = 0x08;
const uint8_t REG_MAG_DATA = 0x0E;
const uint8_t REG_GYR_DATA = 0x14;
const uint8_t REG_QUA_DATA = 0x20;
const uint8_t REG_CALIB_STAT = 0x35;
const uint8_t REG_UNIT_SEL = 0x3B;
const uint8_t REG_OPR_MODE = 0x3D;
const uint8_t MODE_CONFIG = 0x00;
const uint8_t MODE_AMG = 0x07;
const uint8_t MODE_NDOF = 0x0C;

bool raw_mode = false;
uint16_t seq = 0;
unsigned long next_frame = 0;
uint8_t frame[12 + 16 * 27];

void select_mux(int8_t channel) {
  if (channel < 0) return;
  Wire.beginTransmission(MUX_ADDR);
  Wire.write((uint8_t)(1 << channel));
  Wire.endTransmission();
}

void write_reg(const ImuSlot &imu, uint8_t reg, uint8_t value) {
  select_mux(imu.mux_channel);
  Wire.beginTransmission(imu.address);
  Wire.write(reg);
  Wire.write(value);
  Wire.endTransmission();
}

// Reads len bytes from reg into out; on a bus error the bytes are zero (a zero quaternion,
// which the host rejects as bad input rather than taking a stale value).
void read_regs(const ImuSlot &imu, uint8_t reg, uint8_t *out, uint8_t len) {
  select_mux(imu.mux_channel);
  Wire.beginTransmission(imu.address);
  Wire.write(reg);
  bool ok = Wire.endTransmission(false) == 0;
  uint8_t got = ok ? Wire.requestFrom(imu.address, len) : 0;
  for (uint8_t i = 0; i < len; i++) out[i] = (i < got) ? Wire.read() : 0;
}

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

// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF (FRAME.md).
uint16_t crc16(const uint8_t *data, uint16_t len) {
  uint16_t crc = 0xFFFF;
  for (uint16_t i = 0; i < len; i++) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t b = 0; b < 8; b++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : (crc << 1);
  }
  return crc;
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

  uint16_t k = 0;
  frame[k++] = 0xA5;
  frame[k++] = 0x5A;
  frame[k++] = raw_mode ? 1 : 0;
  frame[k++] = N_IMUS;
  frame[k++] = seq & 0xFF;
  frame[k++] = seq >> 8;
  frame[k++] = now & 0xFF;
  frame[k++] = (now >> 8) & 0xFF;
  frame[k++] = (now >> 16) & 0xFF;
  frame[k++] = (now >> 24) & 0xFF;
  for (uint8_t i = 0; i < N_IMUS; i++) {
    // Quaternion w, x, y, z as int16 LSB first: the register order is the frame order. In raw
    // mode the chip does not fuse and these read zero; the host then uses the AMG fields.
    read_regs(IMUS[i], REG_QUA_DATA, &frame[k], 8);
    k += 8;
    read_regs(IMUS[i], REG_CALIB_STAT, &frame[k], 1);
    k += 1;
    if (raw_mode) {
      read_regs(IMUS[i], REG_GYR_DATA, &frame[k], 6);  // 1/16 dps per LSB
      k += 6;
      read_regs(IMUS[i], REG_ACC_DATA, &frame[k], 6);  // 1/100 m/s^2 per LSB
      k += 6;
      read_regs(IMUS[i], REG_MAG_DATA, &frame[k], 6);  // 1/16 uT per LSB
      k += 6;
    }
  }
  uint16_t crc = crc16(&frame[2], k - 2);
  frame[k++] = crc & 0xFF;
  frame[k++] = crc >> 8;
  Serial.write(frame, k);
  seq++;
}
