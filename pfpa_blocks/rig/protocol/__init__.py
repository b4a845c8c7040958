"""The rig's binary serial protocol: the one source of truth for every message layout
(layer ``rig``).

This package is the specification, in five modules re-exported here (``from
pfpa_blocks.rig import protocol as P; P.encode(...)`` as before):

* :mod:`.messages` -- constants, enumerations, every message and its fields' ranges
* :mod:`.rules`    -- the rule table between fields (float32, as the firmware checks it)
* :mod:`.framing`  -- CRC, frames, payload packing, the streaming decoder
* :mod:`.fields`   -- SET_PARAMS / SET_EXCITATION from the package's objects and back
* :mod:`.generate` -- the C header and the docs' message tables

 The firmware's C header
``firmware/pfpa_rig/protocol_gen.h`` is *generated* from it
(``python -m pfpa_blocks.rig.protocol --header firmware/pfpa_rig/protocol_gen.h``) and a
test checks that the committed header equals the generated one. ``docs/protocol.md``
describes the same layouts in prose.

Frame (all multi-byte values little-endian, the AVR's native order)::

    +------+------+------+-----+---------+-----------------+---------+
    | 0xA5 | 0x5A | type | len | seq u16 | payload (len B) | crc u16 |
    +------+------+------+-----+---------+-----------------+---------+

* ``type``: message type (:data:`MESSAGES`); host->firmware types are < 0x80,
  firmware->host types are >= 0x80.
* ``len``: payload length in bytes, at most :data:`MAX_PAYLOAD`.
* ``seq``: per-direction frame counter, +1 for every frame the sender *tries* to send
  (a telemetry frame dropped for lack of buffer space still consumes a number, so the
  receiver sees the gap).
* ``crc``: CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0;
  check value 0x29B1 for ``b"123456789"``) over ``type, len, seq, payload``, sent low
  byte first.

Line: 1,000,000 baud, 8N1 (UBRR = 1 with U2X on a 16 MHz AVR: exact, 0 % error). One
telemetry frame is 38 bytes = 380 us of line time, so a frame every 1 ms tick uses
38 % of the line.
"""
from .messages import (PROTOCOL_VERSION, SYNC, HEADER_LEN, CRC_LEN, MAX_PAYLOAD, BAUD,
                       TICK_HZ, F_CPU, FIRMWARE_VERSION, Field, Message, CONTROLLERS, FLAGS,
                       ACK_RESULTS, ACK_NAMES, ERROR_CODES, POS_RANGE_DETAILS, NO_FIELD,
                       RUN_TICK_STOPPED, G_MIN, FIRMWARE_ESTIMATORS, SET_PARAMS_FIELDS,
                       EXCITATION_KINDS, EXC_MAX_LEVELS, SET_EXCITATION_FIELDS,
                       VALIDATED_FIELDS, MESSAGES, BY_NAME, BY_TYPE, WDT_MAGIC,
                       STIFFNESS_POLY)
from .rules import (Expr, F, Const, Pow2, OneOf, Either, Cond, Rule, ADC_CODES, PRES_GAIN,
                    PRES_ZERO, POS_BAND, POS_SPAN_MIN, RULES, rules_of, SET_PARAMS_RULES,
                    SET_EXCITATION_RULES, Verdict, validate_message, validate_set_params,
                    describe_rejection)
from .framing import (crc16_ccitt_false, crc16_table, encode_frame, pack_payload, encode,
                      unpack_payload, is_host_frame, ProtocolError, Frame, StreamDecoder)
from .fields import (set_params_defaults, estimator_fields, set_params_from,
                     set_excitation_defaults, excitation_fields, excitation_from_fields)
from .generate import (generate_c_header, DOC_BEGIN, DOC_END, generate_message_docs,
                       doc_with_messages, HEADER_PATH, main)
