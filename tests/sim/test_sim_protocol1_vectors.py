"""The e-manual's Protocol 1.0 examples, byte for byte, through the real dynamixel_sdk.

Each vector of tests/data/protocol1-vectors.json is produced by the SDK's Protocol1PacketHandler
and GroupSyncWrite / GroupBulkRead against SimPortHandler; the test asserts the SDK put exactly
the published instruction on the wire and the simulated servos answered exactly the published
status packets.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupBulkRead, GroupSyncWrite, PacketHandler

from armctl.sim import SimChain, SimPortHandler

VECTORS = json.loads((Path(__file__).parent.parent / "data" / "protocol1-vectors.json").read_text())
ph = PacketHandler(1.0)


def _rig(model: str = "AX-12A", ids: tuple[int, ...] = (0, 1, 2)
         ) -> tuple[SimChain, SimPortHandler]:
    chain = SimChain.from_servos([(i, model) for i in ids], protocol=1.0)
    port = SimPortHandler(chain, trace=True)
    assert port.openPort()
    return chain, port


def _checksum(chain: SimChain, port: SimPortHandler) -> None:
    assert ph.writeTxRx(port, 1, 12, 2, [0x64, 0xAA]) == (COMM_SUCCESS, 0)
    assert (chain.servo(1).value("Min Voltage Limit"), chain.servo(1).value("Max Voltage Limit")) \
        == (100, 170)


def _status_error(chain: SimChain, port: SimPortHandler) -> None:
    chain.servo(1).raise_hardware_error(0x20)  # overload
    chain.servo(1).set_temperature(80)  # AX-12A Temperature Limit: 70 degC
    port.trace.clear()
    assert ph.write1ByteTxRx(port, 1, 25, 1) == (COMM_SUCCESS, 0x24)
    del port.trace[0]  # the published example shows only the status packet


def _ping(chain: SimChain, port: SimPortHandler) -> None:
    assert ph.ping(port, 1) == (12, COMM_SUCCESS, 0)
    del port.trace[2:]  # the SDK then reads Model Number; the example stops at the PING


def _read(chain: SimChain, port: SimPortHandler) -> None:
    chain.servo(1).set_temperature(32)
    assert ph.read1ByteTxRx(port, 1, 43) == (32, COMM_SUCCESS, 0)


def _write_broadcast_id(chain: SimChain, port: SimPortHandler) -> None:
    chain.disconnect(0)
    chain.disconnect(1)  # one unknown servo on the bus
    assert ph.write1ByteTxOnly(port, 0xFE, 3, 1) == COMM_SUCCESS
    port.clock.sleep(0.01)
    assert chain.servos[2].id == 1


def _reg_write(chain: SimChain, port: SimPortHandler) -> None:
    assert ph.regWriteTxRx(port, 1, 30, 2, [0xF4, 0x01]) == (COMM_SUCCESS, 0)
    assert chain.servo(1).value("Registered") == 1 and chain.servo(1).goal_ticks == 512


def _action(chain: SimChain, port: SimPortHandler) -> None:
    for sid in (1, 2):
        assert ph.regWriteTxRx(port, sid, 30, 2, [0xF4, 0x01]) == (COMM_SUCCESS, 0)
    port.trace.clear()
    assert ph.action(port, 0xFE) == COMM_SUCCESS
    port.clock.sleep(0.01)
    assert [chain.servo(s).goal_ticks for s in (1, 2)] == [500, 500]
    assert chain.servo(1).value("Registered") == 0


def _factory_reset(chain: SimChain, port: SimPortHandler) -> None:
    chain.servo(0).set_value("Return Delay Time", 0)
    assert ph.factoryReset(port, 0) == (COMM_SUCCESS, 0)
    # The servo with ID 0 is back to the factory's ID 1 and 500 us return delay.
    assert [s.id for s in chain.servos] == [1, 1, 2]
    assert chain.servos[0].value("Return Delay Time") == 250


def _sync_write(chain: SimChain, port: SimPortHandler) -> None:
    group = GroupSyncWrite(port, ph, 30, 4)
    assert group.addParam(0, [0x10, 0x00, 0x50, 0x01])
    assert group.addParam(1, [0x20, 0x02, 0x60, 0x03])
    assert group.txPacket() == COMM_SUCCESS
    port.clock.sleep(0.01)
    assert (chain.servo(0).goal_ticks, chain.servo(0).value("Moving Speed")) == (0x010, 0x150)
    assert (chain.servo(1).goal_ticks, chain.servo(1).value("Moving Speed")) == (0x220, 0x360)


def _bulk_read(chain: SimChain, port: SimPortHandler) -> None:
    chain.servo(1).set_value("Goal Position", 0x8000)
    chain.servo(2).set_present_ticks(0x8000)
    group = GroupBulkRead(port, ph)
    assert group.addParam(1, 30, 2) and group.addParam(2, 36, 2)
    # dynamixel-sdk 4.1.0's GroupBulkRead.txPacket passes Protocol 2.0's fast_option to
    # Protocol1PacketHandler.bulkReadTx (a TypeError); send its own parameters directly.
    group.makeParam()
    assert ph.bulkReadTx(port, group.param, 6) == COMM_SUCCESS
    assert group.rxPacket() == COMM_SUCCESS
    assert group.getData(1, 30, 2) == 0x8000 and group.getData(2, 36, 2) == 0x8000


SCENARIOS: dict[str, tuple[Callable[[SimChain, SimPortHandler], None], dict]] = {
    "checksum": (_checksum, {}),
    "status_error": (_status_error, {}),
    "ping": (_ping, {}),
    "read": (_read, {}),
    "write_broadcast_id": (_write_broadcast_id, {"ids": (7, 8, 9)}),
    "reg_write": (_reg_write, {}),
    "action": (_action, {}),
    "factory_reset": (_factory_reset, {}),
    "sync_write": (_sync_write, {}),
    "bulk_read": (_bulk_read, {"model": "MX-28-P1"}),
}


def test_every_vector_has_a_scenario() -> None:
    assert sorted(v["name"] for v in VECTORS["vectors"]) == sorted(SCENARIOS)


@pytest.mark.parametrize("vector", VECTORS["vectors"], ids=lambda v: v["name"])
def test_emanual_protocol1_example(vector: dict) -> None:
    scenario, kwargs = SCENARIOS[vector["name"]]
    chain, port = _rig(**kwargs)
    if vector["name"] != "write_broadcast_id":
        chain.servo(1)  # the examples' servos exist
    port.trace.clear()
    scenario(chain, port)
    port.clock.sleep(0.01)
    tx = [data for d, data in port.trace if d == "tx"]
    rx = [data for d, data in port.trace if d == "rx"]
    if vector["instruction"] is not None:
        assert tx[-1 if vector["name"] == "action" else 0] == bytes.fromhex(vector["instruction"])
    if vector["status"] is not None:  # None: the e-manual shows no status for it
        assert rx == [bytes.fromhex(s) for s in vector["status"]]
