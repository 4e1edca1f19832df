"""The mission's outputs after the flight: the analysis (OUT/metrics.json, OUT/figures/, the bag's
attachment) and the flight verdict's exit code (mixed into :class:`~isac_bringup.mission_graph.Mission`)."""
from __future__ import annotations

from .mission_params import MissionError
from .mission_processes import Watcher


class MissionOutputs:
    """The end of :class:`~isac_bringup.mission_graph.Mission`: analysis and verdict."""

    def finish(self, watcher: Watcher, timings: dict[str, float]) -> int:
        self.shutdown()
        # wall times have one source: metrics.json (planner clock and bag receive times)
        if self.args.no_analysis:
            self.say(f'bag: {self.out / "bag"} (analysis skipped)')
            return self.conclude(watcher)
        from isac_analysis import analyze
        code = analyze.main([str(self.out / 'bag'), '--out', str(self.out),
                             '--figure-formats', ','.join(self.args.figure_formats),
                             *(['--no-figures'] if self.args.no_figures else [])])
        if code != 0:
            raise MissionError(f'analysis of {self.out / "bag"} failed (exit {code})', code=1)
        from isac_analysis.bag_io import Attachment, BagError, attach
        try:   # the bag carries its result
            attach(self.out / 'bag', [Attachment('metrics.json', (self.out / 'metrics.json').read_bytes(),
                                                 'application/json')])
        except (BagError, OSError) as exc:
            self.say(f'warning: metrics.json not attached to the bag: {exc}')
        return self.conclude(watcher)

    def conclude(self, watcher: Watcher) -> int:
        """The flight verdict (isac_analysis.verdict): exit 0 done, 3 completed with violations.
        From metrics.json; with --no-analysis from the plant's completion report alone (final
        error, saturation: the same numbers metrics.json would carry), sensing not judged."""
        from isac_analysis.verdict import PLANT_BOUNDS, describe, judge
        from isac_common.cliargs import FLIGHT_VIOLATIONS
        if self.args.no_analysis:
            f = watcher.flight
            verdict = judge({'final_position_error_m': f.final_position_error_m,
                             'saturation_time_s': f.saturation_time_s,
                             'horizon_s': f.horizon_s or self.scenario.horizon_s}, self.bounds, only=PLANT_BOUNDS)
            where = f'bag {self.out / "bag"}; `isac analyze {self.out}` judges the sensing bound too'
        else:
            import json
            verdict = json.loads((self.out / 'metrics.json').read_text())['verdict']
            where = (f'{self.out / "metrics.json"}, figure data in {self.out / "figures"} (isac figures {self.out} '
                     f'draws them)' if self.args.no_figures else
                     f'{self.out / "metrics.json"}, figures in {self.out / "figures"}')
        self.say(f'{describe(verdict)}: {where}')
        return 0 if verdict['held'] else FLIGHT_VIOLATIONS
