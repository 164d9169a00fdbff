# The ESC gateway's builds, included by the top Makefile; everything lands in build/.
#   build/esc_gateway.elf       the sketch for the ATmega2560 (avr-gcc against avr-libc)
#   build/esc_gateway_50hz.elf  the same at the slowest pulse rate, for the tests
#   build/esc_gateway_arduino.elf  the sketch as the Arduino IDE builds it: Debian's
#                               Arduino core (arduino-core-avr) with its init() and main()
#   build/gwsim                 the simavr harness
#   build/gw_host_tests         the C codec and state machine on the host, sanitized
FW_DIR      := firmware/arduino
SKETCH_DIR  := $(FW_DIR)/esc_gateway
BUILD       ?= build
AVR_PACKAGES := gcc-avr binutils-avr avr-libc arduino-core-avr simavr libsimavr-dev libelf-dev \
                gcc libc6-dev

AVR_FLAGS   := -mmcu=atmega2560 -DF_CPU=16000000UL -Os -Wall -Wextra -Werror \
               -ffunction-sections -fdata-sections
AVR_CFLAGS  := $(AVR_FLAGS) -std=gnu99
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics
SKETCH_SRC  := $(SKETCH_DIR)/esc_gateway.ino $(SKETCH_DIR)/gw_codec.c $(SKETCH_DIR)/gw_codec.h \
               $(SKETCH_DIR)/gw_logic.c $(SKETCH_DIR)/gw_logic.h $(FW_DIR)/standalone/main.cpp

HOST_CFLAGS := -std=c99 -g -O1 -Wall -Wextra -Werror -pedantic -fsanitize=address,undefined \
               -fno-sanitize-recover=all -fno-omit-frame-pointer

.PHONY: toolchain firmware

## toolchain: install the AVR compiler and simavr (and the top Makefile's TEST_PACKAGES) with apt-get,
## only what is missing
toolchain:
	@missing=""; for p in $(AVR_PACKAGES) $(TEST_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'install ok installed' || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi

## firmware: the sketch, its 50 Hz variant, the simavr harness and the host C tests
firmware: $(BUILD)/esc_gateway.elf $(BUILD)/esc_gateway_50hz.elf $(BUILD)/esc_gateway_arduino.elf \
          $(BUILD)/gwsim $(BUILD)/gw_host_tests

# One command per ELF: the .ino is C++ (as the Arduino IDE compiles it), the codec C.
define avr_elf
	@mkdir -p $(BUILD)/avr-$(2)
	avr-gcc $(AVR_CFLAGS) $(3) -c $(SKETCH_DIR)/gw_codec.c -o $(BUILD)/avr-$(2)/gw_codec.o
	avr-gcc $(AVR_CFLAGS) $(3) -c $(SKETCH_DIR)/gw_logic.c -o $(BUILD)/avr-$(2)/gw_logic.o
	avr-g++ $(AVR_CXXFLAGS) $(3) -x c++ -c $(SKETCH_DIR)/esc_gateway.ino -o $(BUILD)/avr-$(2)/esc_gateway.o
	avr-g++ $(AVR_CXXFLAGS) -c $(FW_DIR)/standalone/main.cpp -o $(BUILD)/avr-$(2)/main.o
	avr-gcc -mmcu=atmega2560 -Wl,--gc-sections $(BUILD)/avr-$(2)/*.o -o $(1)
endef

$(BUILD)/esc_gateway.elf: $(SKETCH_SRC)
	$(call avr_elf,$@,default,)
	avr-size $@

$(BUILD)/esc_gateway_50hz.elf: $(SKETCH_SRC)
	$(call avr_elf,$@,50hz,-DESC_PULSE_RATE_HZ=50)

# The IDE's recipe for a Mega 2560 (Arduino 1.8.7's platform.txt, less LTO): the core
# compiled into an archive, the .ino with Arduino.h in front, the sketch's .c files.
ARDUINO_AVR := /usr/share/arduino/hardware/arduino/avr
ARDUINO_FLAGS := -mmcu=atmega2560 -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 \
                 -DARDUINO_ARCH_AVR -Os -ffunction-sections -fdata-sections \
                 -I$(ARDUINO_AVR)/cores/arduino -I$(ARDUINO_AVR)/variants/mega
ARDUINO_CXXFLAGS := -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -DDECIMAL_DIG=__DECIMAL_DIG__

$(BUILD)/avr-arduino/core.a:
	@mkdir -p $(BUILD)/avr-arduino/core
	cd $(BUILD)/avr-arduino/core && for f in $(ARDUINO_AVR)/cores/arduino/*.c; do \
	  avr-gcc $(ARDUINO_FLAGS) -std=gnu11 -c $$f -o $$(basename $$f).o || exit 1; done; \
	for f in $(ARDUINO_AVR)/cores/arduino/*.cpp; do \
	  avr-g++ $(ARDUINO_FLAGS) $(ARDUINO_CXXFLAGS) -c $$f -o $$(basename $$f).o || exit 1; done
	avr-gcc-ar rcs $@ $(BUILD)/avr-arduino/core/*.o

$(BUILD)/esc_gateway_arduino.elf: $(SKETCH_SRC) $(BUILD)/avr-arduino/core.a
	avr-gcc $(ARDUINO_FLAGS) -std=gnu11 -Wall -Wextra -Werror -c $(SKETCH_DIR)/gw_codec.c -o $(BUILD)/avr-arduino/gw_codec.o
	avr-gcc $(ARDUINO_FLAGS) -std=gnu11 -Wall -Wextra -Werror -c $(SKETCH_DIR)/gw_logic.c -o $(BUILD)/avr-arduino/gw_logic.o
	avr-g++ $(ARDUINO_FLAGS) $(ARDUINO_CXXFLAGS) -Wall -Wextra -Werror -include Arduino.h -x c++ \
	  -c $(SKETCH_DIR)/esc_gateway.ino -o $(BUILD)/avr-arduino/esc_gateway.o
	avr-gcc -mmcu=atmega2560 -Os -Wl,--gc-sections $(BUILD)/avr-arduino/esc_gateway.o \
	  $(BUILD)/avr-arduino/gw_codec.o $(BUILD)/avr-arduino/gw_logic.o $(BUILD)/avr-arduino/core.a -lm -o $@

$(BUILD)/gwsim: $(FW_DIR)/sim/gwsim.c
	@mkdir -p $(BUILD)
	cc -std=c11 -O2 -Wall -Wextra -Werror $< -o $@ -lsimavrparts -lsimavr -lelf -lutil

$(BUILD)/gw_vectors.h: protocols/esc_gateway_vectors.json $(FW_DIR)/tests/vectors_to_c.py
	@mkdir -p $(BUILD)
	python3 $(FW_DIR)/tests/vectors_to_c.py $< $@

$(BUILD)/gw_host_tests: $(FW_DIR)/tests/host_tests.c $(BUILD)/gw_vectors.h $(SKETCH_SRC)
	cc $(HOST_CFLAGS) -I$(SKETCH_DIR) -I$(BUILD) $(FW_DIR)/tests/host_tests.c \
	  $(SKETCH_DIR)/gw_codec.c $(SKETCH_DIR)/gw_logic.c -o $@
