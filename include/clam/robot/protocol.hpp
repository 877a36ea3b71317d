// clam/robot/protocol.hpp - Dynamixel Protocol 2.0 in one include (the protocol/ folder): CRC-16,
// packet encoding with byte stuffing, instruction builders, the streaming decoder, the X-series
// control table, the byte Transport and the POSIX SerialPort, and the DynamixelBus client.
#pragma once

#include <clam/robot/errors.hpp>
#include <clam/robot/protocol/bus.hpp>
#include <clam/robot/protocol/control_table.hpp>
#include <clam/robot/protocol/crc.hpp>
#include <clam/robot/protocol/decoder.hpp>
#include <clam/robot/protocol/packet.hpp>
#include <clam/robot/protocol/serial_port.hpp>
#include <clam/robot/protocol/transport.hpp>
