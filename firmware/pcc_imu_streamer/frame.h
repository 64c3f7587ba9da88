// frame.h: the sketch's I2C reads and its pcc-imu-frame/1 encoder (../FRAME.md).
//
// Kept out of the .ino so a host program can include it with a mocked Wire and check the bytes
// against FRAME.md and the Python driver (tests/test_firmware.py): the board and the host then
// run the same encoder. The includer provides `Wire` (Arduino's TwoWire, or a mock with its
// beginTransmission / write / endTransmission / requestFrom / read) before including this.
#ifndef PCC_FRAME_H
#define PCC_FRAME_H

#include <stdint.h>

#define MUX_ADDR 0x70  // TCA9548A
#define MAX_IMUS 16    // FRAME.md: n is 1..16
#define FRAME_BUFFER_BYTES (12 + MAX_IMUS * 27)

struct ImuSlot {
  int8_t mux_channel;  // -1: on the main bus, else TCA9548A channel 0..7
  uint8_t address;     // 0x28 (ADR low) or 0x29 (ADR high)
};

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

inline void select_mux(int8_t channel) {
  if (channel < 0) return;
  Wire.beginTransmission(MUX_ADDR);
  Wire.write((uint8_t)(1 << channel));
  Wire.endTransmission();
}

inline void write_reg(const ImuSlot &imu, uint8_t reg, uint8_t value) {
  select_mux(imu.mux_channel);
  Wire.beginTransmission(imu.address);
  Wire.write(reg);
  Wire.write(value);
  Wire.endTransmission();
}

// Reads len bytes from reg into out; on a bus error the bytes are zero (a zero quaternion,
// which the host rejects as bad input rather than taking a stale value).
inline void read_regs(const ImuSlot &imu, uint8_t reg, uint8_t *out, uint8_t len) {
  select_mux(imu.mux_channel);
  Wire.beginTransmission(imu.address);
  Wire.write(reg);
  bool ok = Wire.endTransmission(false) == 0;
  uint8_t got = ok ? Wire.requestFrom(imu.address, len) : 0;
  for (uint8_t i = 0; i < len; i++) out[i] = (i < got) ? Wire.read() : 0;
}

// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF (FRAME.md).
inline uint16_t crc16(const uint8_t *data, uint16_t len) {
  uint16_t crc = 0xFFFF;
  for (uint16_t i = 0; i < len; i++) {
    crc ^= (uint16_t)data[i] << 8;
    for (uint8_t b = 0; b < 8; b++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : (crc << 1);
  }
  return crc;
}

// Reads the n IMUs and writes one whole frame into frame (FRAME_BUFFER_BYTES long); returns its
// length. t_us is micros(): uint32_t here because unsigned long is 64 bits on a host.
inline uint16_t build_frame(uint8_t *frame, const ImuSlot *imus, uint8_t n, bool raw_mode,
                            uint16_t seq, uint32_t t_us) {
  uint16_t k = 0;
  frame[k++] = 0xA5;
  frame[k++] = 0x5A;
  frame[k++] = raw_mode ? 1 : 0;
  frame[k++] = n;
  frame[k++] = seq & 0xFF;
  frame[k++] = seq >> 8;
  frame[k++] = t_us & 0xFF;
  frame[k++] = (t_us >> 8) & 0xFF;
  frame[k++] = (t_us >> 16) & 0xFF;
  frame[k++] = (t_us >> 24) & 0xFF;
  for (uint8_t i = 0; i < n; i++) {
    // Quaternion w, x, y, z as int16 LSB first: the register order is the frame order. In raw
    // mode the chip does not fuse and these read zero; the host then uses the AMG fields.
    read_regs(imus[i], REG_QUA_DATA, &frame[k], 8);
    k += 8;
    read_regs(imus[i], REG_CALIB_STAT, &frame[k], 1);
    k += 1;
    if (raw_mode) {
      read_regs(imus[i], REG_GYR_DATA, &frame[k], 6);  // 1/16 dps per LSB
      k += 6;
      read_regs(imus[i], REG_ACC_DATA, &frame[k], 6);  // 1/100 m/s^2 per LSB
      k += 6;
      read_regs(imus[i], REG_MAG_DATA, &frame[k], 6);  // 1/16 uT per LSB
      k += 6;
    }
  }
  uint16_t crc = crc16(&frame[2], k - 2);
  frame[k++] = crc & 0xFF;
  frame[k++] = crc >> 8;
  return k;
}

#endif  // PCC_FRAME_H
