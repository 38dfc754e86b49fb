"""``balancebot emulate``: loopback emulators of the suit and the F/T sensor, speaking the real
wire protocols, to rehearse without hardware."""

from __future__ import annotations

import contextlib

import click

from balancebot.drivers.emulators.netft import NetFTEmulator
from balancebot.drivers.emulators.synthetic_person import MOTIONS, Motion, SyntheticPerson
from balancebot.drivers.emulators.xsens import XsensEmulator


@click.command("xsens")
@click.option("--motion", type=click.Choice(MOTIONS), default="sway", show_default=True)
@click.option("--host", default="127.0.0.1", show_default=True, help="Receiver address.")
@click.option("--port", type=click.IntRange(1, 65535), default=9763, show_default=True)
@click.option(
    "--rate", type=click.FloatRange(1, 1000), default=240.0, show_default=True, help="Hz."
)
@click.option(
    "--duration",
    type=click.FloatRange(0, min_open=True),
    default=None,
    help="Seconds to stream [default: until Ctrl-C].",
)
@click.option(
    "--garbage",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Add one malformed datagram every N samples (0 = none).",
)
def emulate_xsens(
    motion: Motion, host: str, port: int, rate: float, duration: float | None, garbage: int
) -> None:
    """Stream a synthetic standing person as Xsens MVN datagrams (types 02, 20, 24)."""
    with XsensEmulator(SyntheticPerson(motion), host, port, rate, garbage) as emulator:
        extra = f", a malformed datagram every {garbage} samples" if garbage else ""
        length = f"for {duration:g} s" if duration else "until Ctrl-C"
        click.echo(
            f"streaming MVN '{motion}' (types 02, 20, 24) at {rate:g} Hz to {host}:{port}"
            f"{extra}, {length}"
        )
        with contextlib.suppress(KeyboardInterrupt):
            emulator.run(duration)


@click.command("netft")
@click.option("--host", default="127.0.0.1", show_default=True, help="Interface to listen on.")
@click.option("--port", default=49152, show_default=True, help="UDP port to listen on.")
@click.option("--rate", default=1000.0, show_default=True, help="Records per second [Hz].")
def emulate_netft(host: str, port: int, rate: float) -> None:
    """Emulate an ATI Net F/T (RDT over UDP) streaming a zero wrench, 1e6 counts per unit."""
    emulator = NetFTEmulator(host, port, rate_hz=rate)
    click.echo(f"Net F/T emulator on {host}:{emulator.address[1]} at {rate:g} Hz (Ctrl-C stops)")
    try:
        emulator.run()
    except KeyboardInterrupt:
        pass
    finally:
        emulator.stop()


@click.group()
def emulate() -> None:
    """Loopback emulators that speak the real wire protocols (rehearse without hardware)."""


emulate.add_command(emulate_xsens)
emulate.add_command(emulate_netft)
