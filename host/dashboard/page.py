"""The dashboard's page, one Bokeh document per browser session, built on the shared LiveModel: the
nodes' table, the live plots with a line per joint (a rolling window of robot time), the NMT buttons, the
parameter table of a selected drive edited in place, and on the simulated robot the trajectory
with the in-process prediction beside the measured link angle.

The page only listens until a person presses a button or edits a value: every command runs on a
worker thread (a drive's answer takes up to its timeout) and comes back to the page as a message;
a refused value, a drive that vanished or a failed bus is a line in the page, never a traceback,
and the server goes on."""
from __future__ import annotations

import html
import logging
import math
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from typing import Callable

import numpy as np

from bokeh.core.property.validation import without_property_validation
from bokeh.document import Document
from bokeh.layouts import column, row
from bokeh.models import (Button, ColumnDataSource, CustomJS, CustomJSTickFormatter, DataRange1d, DataTable, Div, Select,
                          StringEditor, TableColumn)
from bokeh.plotting import figure

from host.canbus.wire import NmtCommand
from host.control.params import PARAM_TABLE
from host.dashboard.live import COLUMNS, LiveModel, NodeRow, RobotScale
from host.drive import params as P
from host.drive.errors import DriveError, ParameterError
from host.drive.sim import TRAJECTORIES, SimRobot

NODE_FIELDS = ("node", "state", "fault", "last_emcy", "hb_age_s", "crc", "uptime_s")
PARAM_FIELDS = ("index", "name", "value", "unit", "range", "default")
NMT_BUTTONS = (("Start", NmtCommand.START, "success"), ("Stop", NmtCommand.STOP, "warning"),
               ("Reset", NmtCommand.RESET_NODE, "default"), ("Clear fault", NmtCommand.RESET_FAULT, "primary"))
MAX_ROWS_PER_UPDATE = 400     # per joint and update: more are decimated in order (History.since)
PREDICTION_STRIDE = 10        # the prediction's samples plotted: every 10th period
# The y tick labels at one width whatever the values: BokehJS measures every axis label at every
# paint and, when an axis's width changed, lays the page out again. Measured on the paper arm's
# page in chromium: 0.58 of a core against 0.62 with the default formatter (the figures' number
# was what mattered, see _figures). Digits and U+2007 (figure space) are one width in a tabular
# font; the sign's place is kept by U+2007 too.
FIXED_WIDTH_TICKS_JS = """
    const step = ticks.length > 1 ? Math.abs(ticks[1] - ticks[0]) : 1;
    const dec = Math.max(0, Math.min(4, -Math.floor(Math.log10(step || 1) + 1e-9)));
    const s = Math.abs(tick).toFixed(dec);
    const body = (tick < 0 && Number(s) !== 0 ? "\u2212" : "\u2007") + s;
    return "\u2007".repeat(Math.max(0, 9 - body.length)) + body;
"""


def fixed_width_ticks() -> CustomJSTickFormatter:
    """A formatter of its own for every axis: a Bokeh model belongs to one document, and one shared
    by every page's plots left a second browser's session without plots (and the first one's
    updates failing)."""
    return CustomJSTickFormatter(code=FIXED_WIDTH_TICKS_JS)


LOG = logging.getLogger("flexjoint.dashboard")
JOINT_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
AGE_REFRESH_MS = 500          # the heartbeat ages are refreshed twice a second, not every update
# how far behind the server's updates a browser may fall: once the oldest update it has not applied
# is older, the server sends none until it catches up (the rows wait in the history and go with the
# next update, decimated). Without it a browser short of CPU fell behind without bound: its clicks'
# answers came 30 s late (CI, the other test worker beside it). A bound in time, not in updates: 3
# updates in flight (240 ms) cut the page from 12.0-12.4 to 10.2-10.9 updates a second on one CPU
# shared with the server (host/dashboard/bench.py), where the answer to an update is late by itself
MAX_BROWSER_LAG_S = 1.0
RESEND_AFTER_S = 5.0
LOG_BEHIND_UPDATES = 1        # a page held back this many updates or more is a line in the server's log


@dataclass
class DashboardContext:
    """What every page of one server shares: the model, the robot's names, the sim if it is ours."""
    model: LiveModel
    title: str
    joint_names: dict[int, str]
    sim: SimRobot | None = None
    window_s: float = 10.0
    # the server's update period: at 100 ms the page can have at most 10 updates a second, and
    # every callback the server's loop runs late is one fewer (measured attached to the HIL: median
    # 100 ms, p95 122 ms, 9.9-11.0 a second); at 80 ms it keeps the 10 with that jitter
    update_ms: int = 80
    executor: ThreadPoolExecutor = field(default_factory=lambda: ThreadPoolExecutor(2, thread_name_prefix="dash"))


def _esc(s: object) -> str:
    return html.escape(str(s))


class Page:
    """One session's document. `doc` is filled in __init__; every change to it is made on the
    server's loop (the periodic update, a widget's callback, or a worker's next-tick callback)."""

    def __init__(self, doc: Document, ctx: DashboardContext) -> None:
        self.doc, self.ctx, self.model = doc, ctx, ctx.model
        self.cursors: dict[int, int] = {}
        self.sources: dict[int, ColumnDataSource] = {}
        self.pred_sources: dict[int, ColumnDataSource] = {}
        self._figs: dict[str, figure] = {}
        self._pred_shown: tuple[str | None, int] = (None, -1)
        self._param_node: int | None = None
        self._param_shown: list[str] = []         # the value column as last read from the drive
        self._cells: list[str] = []               # the value column as the page shows it
        self._reverting = False
        self._writing: str | None = None           # the parameter whose write is in flight
        self._greeted = False
        self._nodes_shown: dict = {}
        self.updates = 0                           # updates sent; `acked`: the newest the browser applied
        self.skipped = 0                           # updates not sent: the browser was behind
        self._behind_since: int | None = None      # `skipped` when the browser fell behind
        self._sent_at: deque[tuple[int, float]] = deque()   # (update, time sent) not yet applied
        # the browser says which update it applied: its applying of `_seq` sets `_ack` (a change made
        # in BokehJS goes back to the server), in order behind every patch sent before it; and once
        # on load, for the updates made before the page had its document. Models outside the layout:
        # a Div's text changed in it laid the page out again and closed the table's open editor
        self._seq = ColumnDataSource(name="fj-seq", tags=[0])
        self._ack = ColumnDataSource(name="fj-ack", tags=[0])
        ack = CustomJS(args={"seq": self._seq, "ack": self._ack}, code="ack.tags = [seq.tags[0]]")
        self._seq.js_on_change("tags", ack)
        doc.js_on_event("document_ready", ack)
        doc.on_event("client_reconnected", lambda event: self._sent_at.clear())   # what it applied is re-pulled

        self.status = Div(text=self._status_html("waiting for the bus", "info"), width=1200)
        self.nodes_src = ColumnDataSource({f: [] for f in NODE_FIELDS}, name="nodes")
        self.nodes_table = DataTable(source=self.nodes_src, width=900, height=190, index_position=None,
                                     reorderable=False,
                                     columns=[TableColumn(field=f, title=t) for f, t in (
                                         ("node", "node"), ("state", "state"), ("fault", "fault"),
                                         ("last_emcy", "last EMCY"), ("hb_age_s", "heartbeat age, s"),
                                         ("crc", "parameter CRC"), ("uptime_s", "up, s"))])
        self.target = Select(title="NMT to", value="all", options=["all"], width=120)
        buttons = []
        for label, cmd, kind in NMT_BUTTONS:
            b = Button(label=label, button_type=kind, width=100)
            b.on_click(partial(self._nmt, cmd))
            buttons.append(b)
        controls = [self.target, row(*buttons)]
        if ctx.sim is not None:
            self.trajectory = Select(title="trajectory (next pass)", value=ctx.sim.trajectory or "hold",
                                     options=["hold", *TRAJECTORIES], width=200)
            self.trajectory.on_change("value", self._select_trajectory)
            self.cycle_button = Button(label="Stop the master's cycle", button_type="danger", width=220)
            self.cycle_button.on_click(self._toggle_cycle)
            self.unplug = Select(title="drive off the bus (cable pulled)", value="none",
                                 options=["none", *map(str, ctx.sim.nodes)], width=220)
            self.unplug.on_change("value", self._unplug)
            controls += [self.trajectory, self.cycle_button, self.unplug]
        self.plots = column()
        self.param_node = Select(title="parameters of node", value="", options=[""], width=160)
        self.param_node.on_change("value", lambda attr, old, new: self._read_params())
        read_b = Button(label="Read", width=80)
        read_b.on_click(self._read_params)
        store_b = Button(label="STORE", button_type="warning", width=80)
        store_b.on_click(self._store)
        restore_b = Button(label="Restore defaults", width=140)
        restore_b.on_click(self._restore)
        self.params_src = ColumnDataSource({f: [] for f in PARAM_FIELDS}, name="params")
        self.params_src.on_change("data", self._edited)
        self.params_table = DataTable(source=self.params_src, editable=True, width=900, height=560,
                                      index_position=None, reorderable=False, columns=[
                                          TableColumn(field="index", title="#", width=30),
                                          TableColumn(field="name", title="name", width=200),
                                          TableColumn(field="value", title="value (edit)", editor=StringEditor(),
                                                      width=140),
                                          TableColumn(field="unit", title="unit", width=80),
                                          TableColumn(field="range", title="range", width=260),
                                          TableColumn(field="default", title="default", width=100)])
        doc.title = f"flexjoint dashboard: {ctx.title}"
        doc.add_root(column(
            Div(text=f"<h2 style='margin:4px 0'>flexjoint dashboard: {_esc(ctx.title)}</h2>"),
            self.status,
            row(self.nodes_table, column(*controls)),
            self.plots,
            Div(text="<h3 style='margin:4px 0'>Parameters</h3><p style='margin:0'>Edit a value in place "
                     "(Enter writes it and reads it back; parameters change in PRE_OPERATIONAL: Stop first). "
                     "STORE keeps the held block over a reset.</p>"),
            row(self.param_node, read_b, store_b, restore_b),
            self.params_table))
        doc.add_root(self._seq)
        doc.add_root(self._ack)
        doc.add_periodic_callback(self.update, ctx.update_ms)

    # --- messages ------------------------------------------------------------------------------
    @staticmethod
    def _status_html(text: str, kind: str) -> str:
        color = {"info": "#333", "ok": "#1a7f37", "error": "#b42318"}[kind]
        return (f"<div id='fj-status' data-kind='{kind}' style='color:{color};font-family:monospace'>"
                f"{_esc(text)}</div>")

    def say(self, text: str, kind: str = "info") -> None:
        html_ = self._status_html(text, kind)
        if html_ == self.status.text:
            return                       # said already (a failed bus is said at every update): one log line
        self.status.text = html_
        LOG.log(logging.ERROR if kind == "error" else logging.INFO, "page %s: %s", self._session_id(), text)

    def _session_id(self) -> str:
        sc = self.doc.session_context
        return sc.id[:8] if sc is not None else "-"

    def _later(self, fn: Callable[[], object], done: Callable[[object], None], what: str,
               failed: Callable[[], None] | None = None) -> None:
        """fn() on a worker; done(result), or the error's message (and failed()), back on the page's loop."""
        self.say(f"{what} ...")
        fut: Future = self.ctx.executor.submit(fn)

        def error(msg: str) -> None:
            self.say(msg, "error")
            if failed is not None:
                failed()

        def finished(f: Future) -> None:
            try:
                result = f.result()
            except (DriveError, ParameterError) as e:
                msg = f"{what}: {e}"
                self.doc.add_next_tick_callback(lambda: error(msg))
                return
            except Exception as e:          # anything else: a line in the page, the server goes on
                msg = f"{what}: {type(e).__name__}: {e}"
                self.doc.add_next_tick_callback(lambda: error(msg))
                return
            self.doc.add_next_tick_callback(lambda: done(result))

        fut.add_done_callback(finished)

    # --- the periodic update ---------------------------------------------------------------------
    @without_property_validation
    def update(self) -> None:
        # every change of this update in one PATCH-DOC message, not one per change; the values are
        # this module's own (numpy float columns, strings): Bokeh's per-element validation of each
        # streamed column was two thirds of an update
        self.doc.hold("combine")
        try:
            self._update()
        finally:
            self.doc.unhold()

    @property
    def acked(self) -> int:
        return int(self._ack.tags[0]) if self._ack.tags else 0

    def _update(self) -> None:
        m = self.model
        m.pump()
        now = time.monotonic()
        acked = self.acked
        while self._sent_at and self._sent_at[0][0] <= acked:
            self._sent_at.popleft()
        # an ack lost (the socket closed under it; a reconnected browser whose `seq` is already the
        # newest never acks again): after RESEND_AFTER_S held, one update goes anyway and asks again
        if self._sent_at and now - self._sent_at[0][1] > RESEND_AFTER_S:
            self._sent_at.clear()
        if self._sent_at and now - self._sent_at[0][1] > MAX_BROWSER_LAG_S:
            if self._behind_since is None:
                self._behind_since = self.skipped
            self.skipped += 1
            return
        if self._behind_since is not None:
            held = self.skipped - self._behind_since
            if held >= LOG_BEHIND_UPDATES:
                LOG.info("page %s: the browser was more than %.1f s behind; %d updates not sent meanwhile (its "
                         "rows went with the next, decimated)", self._session_id(), MAX_BROWSER_LAG_S, held)
            self._behind_since = None
        self.updates += 1
        self._sent_at.append((self.updates, now))
        self._seq.tags = [self.updates]
        if m.error is not None:
            self.say(f"the bus failed: {m.error} (the page keeps what it has; restart the dashboard "
                     f"once the bus is back)", "error")
        rows = m.nodes()
        self._update_nodes(rows)
        if self.updates == 1 or (not self._greeted and rows):
            self._greeted = bool(rows)
            self.say(f"{len(rows)} drive(s) on the bus: {', '.join(str(r.node) for r in rows) or 'none yet'}"
                     + ("" if rows else " (waiting for a HEARTBEAT)"))
        for n in m.joints():
            if n not in self.sources:
                self._add_joint(n)
            cur, cols = m.history[n].since(self.cursors.get(n, 0), MAX_ROWS_PER_UPDATE)
            self.cursors[n] = cur
            if cols["k"]:
                rollover = max(100, int(self.ctx.window_s / max(self._spacing_s(cols), 1e-4)))
                # numpy columns: Bokeh sends them as binary buffers and concatenates them as arrays
                # (lists were 8 ms an update per joint, JSON-encoded number by number)
                self.sources[n].stream({c: np.asarray(v, dtype=np.float64) for c, v in cols.items()},
                                       rollover=rollover)
        self._update_prediction()

    @staticmethod
    def _spacing_s(cols: dict[str, list]) -> float:
        t = cols["t_s"]
        return (t[-1] - t[0]) / (len(t) - 1) if len(t) > 1 and t[-1] > t[0] else 0.01

    def _update_nodes(self, rows: list[NodeRow]) -> None:
        """A state, fault, EMCY or CRC that changed at once; the heartbeat ages twice a second."""
        data = {f: [getattr(r, f) if f != "hb_age_s" else round(r.hb_age_s, 1) for r in rows] for f in NODE_FIELDS}
        key = {f: v for f, v in data.items() if f not in ("hb_age_s", "uptime_s")}
        if key != self._nodes_shown or self.updates % max(1, round(AGE_REFRESH_MS / self.ctx.update_ms)) == 0:
            self._nodes_shown = key
            if data != dict(self.nodes_src.data):
                self.nodes_src.data = data
        ids = [str(r.node) for r in rows]
        if ["all", *ids] != list(self.target.options):
            self.target.options = ["all", *ids]
            self.param_node.options = ["", *ids]

    def _figures(self) -> dict[str, figure]:
        """The four plots, made with the first joint: one line per joint in each. Chromium paints a
        Bokeh figure in ~7 ms plus ~2.5 ms a 1,000-point line (headless, measured here): a figure
        per joint and quantity took 0.85 of a core for the paper arm's 8 at 10 Hz and would take
        three cores for UR5's 24; the four shared ones take 0.5-0.6 for the paper arm."""
        if self._figs:
            return self._figs
        x = DataRange1d(follow="end", follow_interval=self.ctx.window_s, range_padding=0)
        common = dict(height=250, width=560, x_range=x, x_axis_label="robot time k Ts, s",
                      tools="pan,wheel_zoom,reset,save")
        pred = ", prediction (dashed)" if self.ctx.sim is not None else ""
        self._figs = {
            "pos": figure(title=f"link angle, deg: \u03b8 \u2212 \u0394\u0303 (solid), reference (dotted){pred}", **common),
            "err": figure(title="link error, deg: reference \u2212 (\u03b8 \u2212 \u0394\u0303)", **common),
            "tq": figure(title="torque, Nm: command (solid), the observer's (dashed)", **common),
            "tors": figure(title="torsion, deg: the virtual sensor's \u0394\u0303", **common)}
        for f in self._figs.values():
            f.yaxis.formatter = fixed_width_ticks()
            f.toolbar.autohide = True
        self.plots.children.append(column(row(self._figs["pos"], self._figs["err"]),
                                          row(self._figs["tq"], self._figs["tors"])))
        return self._figs

    def _add_joint(self, node: int) -> None:
        src = ColumnDataSource({c: np.zeros(0) for c in COLUMNS}, name=f"trace_{node}")
        self.sources[node] = src
        figs = self._figures()
        color = JOINT_COLORS[(len(self.sources) - 1) % len(JOINT_COLORS)]
        label = f"{node} {self.ctx.joint_names.get(node, f'joint {node}')}"
        pos = figs["pos"]
        pos.line("t_s", "ref_deg", source=src, color=color, line_dash="dotted", line_width=2)
        pos.line("t_s", "q_hat_deg", source=src, color=color, legend_label=label)
        if self.ctx.sim is not None:
            pred = ColumnDataSource({"t_s": [], "q_deg": []}, name=f"prediction_{node}")
            self.pred_sources[node] = pred
            pos.line("t_s", "q_deg", source=pred, color=color, line_dash="dashed", alpha=0.7)
        figs["err"].line("t_s", "err_deg", source=src, color=color, legend_label=label)
        figs["tq"].line("t_s", "tau_cmd_nm", source=src, color=color, legend_label=label)
        figs["tq"].line("t_s", "tau_obs_nm", source=src, color=color, line_dash="dashed")
        figs["tors"].line("t_s", "torsion_deg", source=src, color=color, legend_label=label)
        for f in figs.values():
            f.legend.location = "top_left"
            f.legend.label_text_font_size = "8pt"
            f.legend.click_policy = "hide"        # a joint's lines hidden from its legend entry

    def _update_prediction(self) -> None:
        sim = self.ctx.sim
        if sim is None:
            return
        shown = sim.pass_info()
        if shown == self._pred_shown or shown[0] is None or shown[1] < 0:
            return
        name, k0 = shown
        self._pred_shown = shown

        def show(pred) -> None:
            ts = self.model.scale.ts_s
            idx = range(0, pred.q_rad.shape[0], PREDICTION_STRIDE)
            for j, n in enumerate(sim.nodes):
                src = self.pred_sources.get(n)
                if src is not None:
                    src.data = {"t_s": [(k0 + i) * ts for i in idx],
                                "q_deg": [math.degrees(pred.q_rad[i, j]) for i in idx]}
            self.say(f"trajectory {name}: pass from k = {k0}; prediction: the in-process loop from rest", "ok")

        self._later(lambda: sim.prediction(name), show, f"predicting the {name} trajectory")

    # --- buttons -----------------------------------------------------------------------------------
    def _targets(self) -> list[int]:
        return [r.node for r in self.model.nodes()] if self.target.value == "all" else [int(self.target.value)]

    def _nmt(self, cmd: NmtCommand) -> None:
        nodes = self._targets()
        net = self.model.net

        def run() -> list[str]:
            out = []
            for n in nodes:
                out.append(f"node {n}: {net.drive(n).nmt(cmd).state.name}")
            return out

        self._later(run, lambda r: self.say(f"NMT {cmd.name}: " + "; ".join(r), "ok"),
                    f"NMT {cmd.name} to node(s) {', '.join(map(str, nodes)) or '(none seen)'}")

    def _select_trajectory(self, attr, old, new) -> None:
        sim = self.ctx.sim
        name = None if new == "hold" else new
        self._later(lambda: sim.select(name), lambda _: self.say(
            f"trajectory {new}: from the next pass (a pass under way finishes first)", "ok"),
            f"selecting the {new} trajectory")

    def _toggle_cycle(self) -> None:
        sim = self.ctx.sim
        running = not sim.cycle_paused
        sim.pause_cycle(running)
        self.cycle_button.label = "Run the master's cycle" if running else "Stop the master's cycle"
        self.say("the master's cycle stopped: the drives' SYNC watchdog will trip" if running
                 else "the master's cycle runs again (a faulted drive needs Clear fault and Start)", "info")

    def _unplug(self, attr, old, new) -> None:
        sim = self.ctx.sim
        for n in list(sim.unplugged):
            sim.unplug(n, False)
        if new != "none":
            sim.unplug(int(new), True)
            self.say(f"drive {new} is off the bus: its heartbeat age grows, and what is sent to it times out", "info")
        else:
            self.say("every drive is on the bus again", "info")

    # --- parameters ----------------------------------------------------------------------------
    def _read_params(self) -> None:
        if not self.param_node.value:
            return
        node = int(self.param_node.value)
        net = self.model.net

        def run():
            return net.drive(node).dump()

        def show(values) -> None:
            self._param_node = node
            self._param_shown = [values[p.name].text() for p in PARAM_TABLE]
            self._cells = list(self._param_shown)
            self._reverting = True
            self.params_src.data = {
                "index": [p.index for p in PARAM_TABLE], "name": [p.name for p in PARAM_TABLE],
                "value": list(self._param_shown), "unit": [p.unit for p in PARAM_TABLE],
                "range": [P.range_text(p) for p in PARAM_TABLE],
                "default": ["(required)" if p.default_micro is None else P.ParamValue(p, p.default_micro).text()
                            for p in PARAM_TABLE]}
            self._reverting = False
            cpr, ts = values["counts_per_rev"].value, values["ts_s"].value
            sc = self.model.scale
            self.model.set_scale(RobotScale({**sc.counts_per_rev, node: int(cpr)}, float(ts)))
            self.say(f"node {node}: {len(values)} parameters read", "ok")

        self._later(run, show, f"reading node {node}'s parameters")

    def _edited(self, attr, old, new) -> None:
        if self._reverting or self._param_node is None:
            return
        # the cell this edit changed: where the table differs from what it showed before the edit
        # (kept here: Bokeh's `old` of a patched list column is the patched list itself); a cell
        # whose write is still in flight differs from the drive's value, but not from that
        values = [str(v) for v in new.get("value", [])]
        changed = [i for i, (a, b) in enumerate(zip(values, self._cells)) if a != b]
        self._cells = values
        if not changed:
            return
        i = changed[0]
        if self._writing is not None:
            self._revert(i)
            self.say(f"refused in the page, nothing sent: the write of {self._writing} is still in flight", "error")
            return
        p, text, node = PARAM_TABLE[i], str(values[i]).strip(), self._param_node
        try:
            P.to_micro(p, text)
        except ParameterError as e:
            self._revert(i)
            self.say(f"refused in the page, nothing sent: {e}", "error")
            return
        net = self.model.net

        def run():
            d = net.drive(node)
            d.write(p.name, text)
            return d.read(p.name)

        def show(v) -> None:
            self._writing = None
            self._param_shown[i] = v.text()
            self._revert(i)
            self.say(f"node {node}: {p.name} = {v.text()} {p.unit} written and read back", "ok")

        def refused() -> None:       # a refused write leaves the cell as the drive holds it
            self._writing = None
            self._revert(i)

        self._writing = p.name
        self._later(run, show, f"writing {p.name} = {text} to node {node}", failed=refused)

    def _revert(self, i: int) -> None:
        self._reverting = True
        try:
            self.params_src.patch({"value": [(i, self._param_shown[i])]})
            self._cells[i] = self._param_shown[i]
        finally:
            self._reverting = False

    def _block_node(self) -> int | None:
        """The node whose block the table shows (STORE, restore act on it), or None, said."""
        if self._param_node is None:
            self.say("select a node's parameters first", "error")
        return self._param_node

    def _store(self) -> None:
        node = self._block_node()
        if node is None:
            return
        net = self.model.net
        self._later(lambda: net.drive(node).store(), lambda crc: self.say(
            f"node {node}: block STOREd, CRC 0x{crc:08X}", "ok"), f"STORE on node {node}")

    def _restore(self) -> None:
        node = self._block_node()
        if node is None:
            return
        net = self.model.net

        def done(crc) -> None:
            self.say(f"node {node}: factory defaults held (CRC 0x{crc:08X}; STORE keeps them)", "ok")
            self._read_params()

        self._later(lambda: net.drive(node).restore_defaults(), done, f"restoring node {node}'s defaults")

