// Host build of the sketch's frame encoder (firmware/pcc_imu_streamer/frame.h) on a mocked I2C
// bus, for tests/test_firmware.py.
//
// The mock is written from the datasheets, not from frame.h: BNO055s hold their page-0
// registers at the datasheet addresses (an auto-incrementing register pointer, set by the first
// byte written), a TCA9548A at 0x70 routes its enabled channels, and an address that no visible
// device answers is NACKed. Reading a register the encoder should not read, reading more than
// was requested, or two visible devices answering one address stops the program, so a wrong
// register, length or mux selection in frame.h fails the test instead of sending plausible bytes.
//
// stdin, whitespace-separated:
//   frame RAW SEQ T_US N              then N lines of
//   imu CHANNEL ADDRESS PRESENT qw qx qy qz calib gx gy gz ax ay az mx my mz
// (CHANNEL -1: main bus; register values as the chip stores them). stdout: each frame's bytes
// in hex, one frame a line.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <vector>

namespace {

const uint8_t TCA9548A = 0x70;
// BNO055 page 0 (datasheet table 4-2): where each value lives, LSB first.
const uint8_t ACC_DATA_X_LSB = 0x08;
const uint8_t MAG_DATA_X_LSB = 0x0E;
const uint8_t GYR_DATA_X_LSB = 0x14;
const uint8_t QUA_DATA_W_LSB = 0x20;
const uint8_t CALIB_STAT = 0x35;

[[noreturn]] void fail(const char *what, unsigned value) {
  std::fprintf(stderr, "mock bus: %s 0x%02X\n", what, value);
  std::exit(2);
}

struct Bno055 {
  int channel;  // -1: main bus
  uint8_t address;
  uint8_t regs[128];
  uint8_t pointer;
};

class MockWire {
 public:
  std::vector<Bno055> devices;

  void reset() {
    devices.clear();
    mux_mask_ = 0;
    rx_.clear();
  }
  void beginTransmission(uint8_t address) {
    tx_address_ = address;
    tx_.clear();
  }
  size_t write(uint8_t byte) {
    tx_.push_back(byte);
    return 1;
  }
  // 0: ACK; 2: NACK on the address (Arduino's codes).
  uint8_t endTransmission(bool stop = true) {
    (void)stop;  // a repeated start changes nothing for these devices
    if (tx_address_ == TCA9548A) {
      if (tx_.size() != 1) fail("TCA9548A takes one control byte, got", tx_.size());
      mux_mask_ = tx_[0];
      return 0;
    }
    Bno055 *d = visible(tx_address_);
    if (d == nullptr) return 2;
    if (!tx_.empty()) {
      d->pointer = tx_[0];
      for (size_t i = 1; i < tx_.size(); i++) d->regs[d->pointer++ & 0x7F] = tx_[i];
    }
    return 0;
  }
  uint8_t requestFrom(uint8_t address, uint8_t len) {
    if (!rx_.empty()) fail("bytes left unread before a request to", address);
    Bno055 *d = visible(address);
    if (d == nullptr) return 0;
    for (uint8_t i = 0; i < len; i++) {
      uint8_t reg = d->pointer++ & 0x7F;
      if (!readable(reg)) fail("read of a register no frame field holds:", reg);
      rx_.push_back(d->regs[reg]);
    }
    return len;
  }
  int read() {
    if (rx_.empty()) fail("read past the requested bytes at", tx_address_);
    int byte = rx_.front();
    rx_.pop_front();
    return byte;
  }

 private:
  uint8_t tx_address_ = 0;
  std::vector<uint8_t> tx_;
  std::deque<uint8_t> rx_;
  uint8_t mux_mask_ = 0;

  static bool readable(uint8_t reg) {
    return (reg >= ACC_DATA_X_LSB && reg < GYR_DATA_X_LSB + 6) ||
           (reg >= QUA_DATA_W_LSB && reg < QUA_DATA_W_LSB + 8) || reg == CALIB_STAT;
  }
  Bno055 *visible(uint8_t address) {
    Bno055 *found = nullptr;
    for (Bno055 &d : devices) {
      bool routed = d.channel < 0 || (mux_mask_ >> d.channel) & 1;
      if (d.address != address || !routed) continue;
      if (found != nullptr) fail("two devices answer", address);
      found = &d;
    }
    return found;
  }
};

MockWire Wire;

}  // namespace

#include "frame.h"

namespace {

void put_int16(uint8_t *regs, uint8_t reg, long value) {
  if (value < -32768 || value > 32767) fail("not an int16 register value:", (unsigned)value);
  uint16_t u = (uint16_t)(int16_t)value;
  regs[reg] = u & 0xFF;
  regs[reg + 1] = u >> 8;
}

long next_int() {
  long v;
  if (std::scanf("%li", &v) != 1) fail("malformed input near frame byte", 0);
  return v;
}

}  // namespace

int main() {
  char word[8];
  uint8_t frame[FRAME_BUFFER_BYTES];
  while (std::scanf("%7s", word) == 1) {
    if (std::strcmp(word, "frame") != 0) fail("expected 'frame', got a word starting", word[0]);
    bool raw = next_int() != 0;
    uint16_t seq = (uint16_t)next_int();
    uint32_t t_us = (uint32_t)next_int();
    long n = next_int();
    if (n < 1 || n > MAX_IMUS) fail("IMU count out of 1..16:", (unsigned)n);
    Wire.reset();
    std::vector<ImuSlot> slots;
    for (long i = 0; i < n; i++) {
      if (std::scanf("%7s", word) != 1 || std::strcmp(word, "imu") != 0) fail("expected 'imu'", 0);
      Bno055 d;
      d.channel = (int)next_int();
      d.address = (uint8_t)next_int();
      bool present = next_int() != 0;
      std::memset(d.regs, 0, sizeof d.regs);
      d.pointer = 0;
      for (int j = 0; j < 4; j++) put_int16(d.regs, QUA_DATA_W_LSB + 2 * j, next_int());
      d.regs[CALIB_STAT] = (uint8_t)next_int();
      for (uint8_t base : {GYR_DATA_X_LSB, ACC_DATA_X_LSB, MAG_DATA_X_LSB})
        for (int j = 0; j < 3; j++) put_int16(d.regs, base + 2 * j, next_int());
      if (present) Wire.devices.push_back(d);
      slots.push_back({(int8_t)d.channel, d.address});
    }
    uint16_t len = build_frame(frame, slots.data(), (uint8_t)n, raw, seq, t_us);
    for (uint16_t i = 0; i < len; i++) std::printf("%02x", frame[i]);
    std::printf("\n");
  }
  return 0;
}
