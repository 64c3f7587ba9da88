# Builds the sketch for an Arduino Uno with Debian's arduino-mk (docs/firmware.md):
#   make                                   compile into build-uno/ (flash and RAM use at the end)
#   make upload MONITOR_PORT=/dev/ttyACM0  flash the board on that port
# Packages: arduino-core-avr arduino-mk gcc-avr avr-libc.
BOARD_TAG = uno
ARDUINO_LIBS = Wire
# Debian's AVR core (WString.cpp) needs DECIMAL_DIG, which its avr-libc does not define; the
# sketch uses no String, so the value does not matter.
CPPFLAGS += -DDECIMAL_DIG=17
ARDMK_DIR ?= /usr/share/arduino
include $(ARDMK_DIR)/Arduino.mk
