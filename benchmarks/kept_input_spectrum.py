"""What keeping the law's input spectrum instead of transforming the applied input would change.

An exact update transforms the applied input ``f_l = calibration(float32 pulse width)`` every layer
(``silc_ros/loop/controller.py``). The alternative, one forward and one inverse FFT per layer, keeps
``F_{l+1}`` as the law computed it wherever nothing clipped. This script prints layers with the printer
in the loop for both and how far the pulse-width maps drift apart (docs/update_speed.md quotes it).

Run: ``.venv/bin/python benchmarks/kept_input_spectrum.py [--layers 20] [--size 100] [--seed 0]``
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from silc_ros.laws.presets import preset  # noqa: E402
from silc_ros.loop.simulator import build_controller  # noqa: E402
from silc_ros.model.plant import EjetPrinter, PrinterConfig  # noqa: E402
from silc_ros.model.references import flat_film  # noqa: E402


class KeptSpectrumUpdate:
    """The update with ``F_{l+1}`` kept from the law where no pixel clipped (constant reference only)."""

    def __init__(self, controller):
        self.ctl = controller
        self.grid, self.law, self.cal = controller.grid, controller.law, controller.calibration
        self.reference = self.grid.forward(controller.reference.increment_nm)
        self.layer, self.kept = 0, None

    def start(self, substrate):
        self.previous = self.grid.forward(np.asarray(substrate, np.float32).astype(float))
        self.input_spectrum = self.grid.forward(self.cal.input_um(self.ctl.first_pulse_width_us))
        return self.ctl.first_pulse_width_us

    def update(self, scan):
        self.layer += 1
        spectrum = self.grid.forward(np.asarray(scan, np.float32).astype(float))
        law_spectrum = self.law.apply_to_scan(self.input_spectrum, spectrum, self.previous, self.reference,
                                              self.reference, self.reference, self.layer)
        next_input = self.grid.inverse(law_spectrum)
        wanted = self.cal.pulse_width_us(next_input)
        pulse = self.cal.saturate_us(wanted).astype(np.float32)
        clipped = np.any((next_input < 0) | (wanted > self.cal.max_pulse_us) | (wanted < self.cal.min_pulse_us))
        self.input_spectrum = self.grid.forward(self.cal.input_um(pulse)) if clipped else law_spectrum
        self.previous = spectrum
        return pulse, not clipped


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layers", type=int, default=20, help="layers per job (default 20)")
    parser.add_argument("--size", type=int, default=100, help="grid side in pixels (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="printer seed (default 0)")
    args = parser.parse_args()
    print(f"{'law':8s} {'kept layers':>11s} {'pixels differing: layer 5':>26s} {'layer ' + str(args.layers):>9s} "
          f"{'max relative difference':>24s}")
    for test in (2, 4, 6):
        config = PrinterConfig(rows=args.size, cols=args.size, seed=args.seed)
        reference = flat_film(config.shape)
        exact_printer, kept_printer = EjetPrinter(config), EjetPrinter(config)
        exact = build_controller(preset(test), config, reference)
        kept = KeptSpectrumUpdate(build_controller(preset(test), config, reference))
        exact_pulse, kept_pulse = exact.start(exact_printer.scan()), kept.start(kept_printer.scan())
        differing, largest, kept_layers = [], 0.0, 0
        for _ in range(args.layers):
            exact_printer.print_layer(exact_pulse)
            kept_printer.print_layer(kept_pulse)
            exact_pulse, _ = exact.update(exact_printer.scan())
            kept_pulse, was_kept = kept.update(kept_printer.scan())
            kept_layers += was_kept
            differing.append(np.count_nonzero(exact_pulse != kept_pulse) / exact_pulse.size)
            scale = np.maximum(np.abs(exact_pulse.astype(float)), np.finfo(float).tiny)
            largest = max(largest, float(np.max(np.abs(exact_pulse.astype(float) - kept_pulse) / scale)))
        print(f"test {test:<3d} {kept_layers:>5d}/{args.layers:<5d} {100 * differing[min(4, args.layers - 1)]:>25.1f}% "
              f"{100 * differing[-1]:>8.1f}% {largest:>24.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
