"""Multi-rate fixed-step co-simulation on an integer clock (Jacobi or Gauss-Seidel).

Semantics (also in the README, "Stepping semantics"):

- Instance i has communication points ``offset_i + k h_i`` (ticks); with an offset > 0 its
  first step is the short step ``[0, offset_i]``. The last step is cut at the stop time.
- At a communication point t an instance applies its due events, reads its inputs, steps
  ``[t, t + h]`` and *publishes* its outputs, stamped with the step's end ``t + h``.
- A connection with delay d gives the consumer, at its point t, the most recent value
  whose stamp is ``<= t - d`` (before any is, the producer's initial output).
- Jacobi: the stamp is the end of the producer's step, so a consumer at t sees the
  output of a producer step that ended at or before t; the master adds one producer step
  of lag to every connection (a value computed from inputs at t - h_p reaches a consumer
  at t).
- Jitter (optional, per instance, with offset 0): point k >= 1 is ``k h + e_k`` with e_k
  a seeded uniform integer draw in ``[-jitter, jitter]`` ticks (``jitter < h / 2``, so the
  order of points is kept); the same seed gives the same points.
- Gauss-Seidel: instances due at the same instant step in ``order``; on a connection
  whose producer comes before its consumer the stamp is the *start* of the producer's
  step, so the consumer at t already sees the output of the producer's step that began at
  t (no master lag); connections running against the order behave as under Jacobi.

- Calls made: an instance's inputs are set before a step only when one of them changed
  since they were last set (or an event was applied to it); its outputs are fetched after
  a step only when a consumer or the recorder will read that publication (``reads``; every
  step on jittered schedules). FMI keeps an input's value until it is set again and allows
  outputs to go unread, so every value any instance or the recorder sees is the same as with
  a set and a fetch on every step (``lazy=False``; checked by tests/test_reads.py).

Slaves are anything with ``set_inputs(list)``, ``do_step(t_s, h_s)``, ``get_outputs()``
(a new sequence on every call: the recorder keeps it) and ``set_value(name, value)``: FMU
instances in a run, mock slaves in the tests and in the loop-delay calculation.
"""
from __future__ import annotations

from collections import deque
from itertools import repeat
from dataclasses import dataclass, field

from . import compiled_loop, interrupts
from .reads import ReadPlan


@dataclass
class Node:
    """One instance as the algorithm sees it (all times in ticks)."""

    name: str
    slave: object
    step: int
    offset: int = 0
    inputs: list = field(default_factory=list)   # input names, in set_inputs order (Real first, then others)
    outputs: list = field(default_factory=list)  # output names, in get_outputs order (Real first, then others)
    initial_outputs: list = field(default_factory=list)
    events: list = field(default_factory=list)   # [(tick, variable, value)] sorted by tick
    jitter: int = 0          # ticks: each point k >= 1 moves by a seeded uniform draw in [-jitter, jitter]
    jitter_seed: int = 0


@dataclass
class Link:
    """A resolved connection: producer output -> consumer input, delay in ticks."""

    src: int
    src_pos: int
    dst: int
    dst_pos: int
    delay: int = 0


class Entry:
    """One node's part of the stepping loop, everything it needs looked up once
    (``Stepper.run``): its index, bound slave calls, input groups (``inputs``: (queue,
    delay, picks), or ``contiguous``: (queue, delay, a, b) for one slice of one producer),
    the queues it publishes to (``at_start``/``at_end`` stamps), its events, step and
    offset in ticks, ``regular`` (no jitter), its recorded history and its fetch flags, and
    ``h``: its step in seconds, ``step / ticks_per_second`` (the float every full step hands
    the FMU), and ``publish_end``: the ``append`` of its history and of every end-stamped
    queue, which each get one ``(end tick, outputs)`` tuple."""

    __slots__ = ("i", "node", "set_inputs", "do_step", "get_outputs", "inputs", "at_start", "at_end", "n_in",
                 "events", "step", "offset", "regular", "hist", "contiguous", "fetch", "h", "publish_end")

    def __init__(self, **fields):
        for name in self.__slots__:
            setattr(self, name, fields[name])


class Stepper:
    """Runs nodes and links from 0 to ``stop`` ticks; see the module docstring.

    ``record`` is a list of ``(label, "out"|"in", node index, position)``; the values are
    sampled at the ticks in ``record_ticks`` and handed to ``sink(tick, values)`` (the
    compiled loop writes them into a sink that is a run's ``recording.Recording`` itself,
    calling it only for a row that diverges or finds the room full).
    ``lazy=False`` sets every input and fetches every output on every step.
    """

    def __init__(self, nodes, links, stop: int, ticks_per_second: int, gauss_seidel=False, order=None,
                 record=(), record_ticks=(), sink=None, lazy=True):
        self.nodes = list(nodes)
        self._links = list(links)
        self.lazy = lazy
        self.gauss_seidel = gauss_seidel
        self.stop = stop
        self.tps = ticks_per_second
        self.order = list(order) if order is not None else list(range(len(self.nodes)))
        rank = {n: r for r, n in enumerate(self.order)}
        # one queue of published output lists per (producer, consumer, delay, stamp kind): a
        # consumer reading several outputs of one producer pops one queue and picks them
        self.in_groups = [[] for _ in self.nodes]     # per consumer: (queue, delay, [(dst_pos, src_pos)])
        self.out_groups = [[] for _ in self.nodes]    # per producer: (queue, use_start)
        groups: dict = {}
        covered = [set() for _ in self.nodes]
        for ln in links:
            use_start = gauss_seidel and rank[ln.src] < rank[ln.dst]
            key = (ln.src, ln.dst, ln.delay, use_start)
            if key not in groups:
                q = deque([(-1 << 62, list(self.nodes[ln.src].initial_outputs))])
                groups[key] = (q, ln.delay, [])
                self.in_groups[ln.dst].append(groups[key])
                self.out_groups[ln.src].append((q, use_start))
            groups[key][2].append((ln.dst_pos, ln.src_pos))
            covered[ln.dst].add(ln.dst_pos)
        for i, n in enumerate(self.nodes):
            missing = [name for p, name in enumerate(n.inputs) if p not in covered[i]]
            if missing:
                raise ValueError(f"{n.name}: inputs without a link: {missing}")
        self.applied = [[0.0] * len(n.inputs) for n in self.nodes]
        # recorded outputs read each node's history of published output lists (end stamps,
        # as under Jacobi): one append per step for all of a node's outputs
        self.record = []
        self.history = [None] * len(self.nodes)
        for label, kind, idx, pos in record:
            if kind == "out":
                if self.history[idx] is None:
                    self.history[idx] = deque([(-1 << 62, list(self.nodes[idx].initial_outputs))])
                self.record.append((label, self.history[idx], idx, pos))
            else:
                self.record.append((label, None, idx, pos))
        self.record_ticks = list(record_ticks)
        self.sink = sink
        self.steps = [0] * len(self.nodes)
        self.time = 0
        # jitter: one seeded generator per node, drawn in step order (reproducible)
        import random
        self._index = {id(n): i for i, n in enumerate(self.nodes)}
        self._k = [0] * len(self.nodes)
        self._rngs = [random.Random(f"{n.jitter_seed}:{n.name}") for n in self.nodes]

    def _next_point(self, node: Node, t: int) -> int:
        if node.jitter:
            i = self._index[id(node)]
            self._k[i] += 1
            nominal = self._k[i] * node.step
            if nominal >= self.stop:          # the stop time is never moved
                return self.stop
            return min(nominal + self._rngs[i].randint(-node.jitter, node.jitter), self.stop)
        if t < node.offset:
            nxt = node.offset
        else:
            nxt = node.offset + ((t - node.offset) // node.step + 1) * node.step
        return min(nxt, self.stop)

    def _record_plan(self) -> list:
        """``[(history or None, node index, [(slot, position)])]``: one entry per recorded
        node's outputs (read from its history) and per node's applied inputs."""
        plan, where = [], {}
        for slot, (_, q, idx, pos) in enumerate(self.record):
            key = (idx, q is None)
            if key not in where:
                where[key] = len(plan)
                plan.append((q, idx, []))
            plan[where[key]][2].append((slot, pos))
        out = []
        for q, idx, picks in plan:      # a whole list into consecutive slots: one slice assignment
            size = len(self.nodes[idx].outputs if q is not None else self.nodes[idx].inputs)
            whole = [p for _, p in picks] == list(range(size)) and \
                [sl for sl, _ in picks] == list(range(picks[0][0], picks[0][0] + size))
            out.append((q, idx, tuple(picks), (picks[0][0], picks[0][0] + size) if whole else None))
        return out

    def _record(self, upto: int) -> None:
        """Hand the rows of the record ticks before ``upto`` to the sink."""
        ticks = self.record_ticks
        k, n = self._rec_pos, len(ticks)
        while k < n and ticks[k] < upto:
            self.sink(ticks[k], self._row(ticks[k]))
            self._rec_pos = k = k + 1

    def _row(self, tick: int) -> list:
        """The recorded values at ``tick``: each output's newest publication ended by then,
        each input as last applied."""
        applied = self.applied
        values = [0.0] * len(self.record)
        for q, idx, picks, whole in self._rec_plan:
            if q is None:
                src = applied[idx]
            else:
                while len(q) > 1 and q[1][0] <= tick:
                    q.popleft()
                src = q[0][1]
            if whole is not None:
                values[whole[0]:whole[1]] = src
            else:
                for slot, pos in picks:
                    values[slot] = src[pos]
        return values

    def record_stop(self) -> None:
        """After the loop stopped early (a failure, an FMU's request to end, an interrupt;
        not a divergence, whose row is the last one): the rows before ``self.time``, the last
        communication point every instance completed, and the row at it (a record tick or
        not) when every value a complete run would record there is known: the inputs that
        instances still due there would apply (``_inputs_known``), and every output's newest
        publication ended by then (``_output_at``)."""
        if self.sink is None or not hasattr(self, "_rec_plan"):
            return
        t = self.time
        self._record(t)
        due = [i for i, p in enumerate(getattr(self, "_nxt", ())) if p == t]
        if not all(self._inputs_known(i, t) for i in due):
            return
        for i in due:
            self.applied[i] = self._inputs_at(i, t)
        if not all(self._output_at(i, t, i in due) for i, h in enumerate(self.history) if h is not None):
            return
        self.sink(t, self._row(t))
        if self._rec_pos < len(self.record_ticks) and self.record_ticks[self._rec_pos] == t:
            self._rec_pos += 1

    def _inputs_known(self, i: int, t: int) -> bool:
        """Whether node i's inputs at tick t are published already: not so on a Gauss-Seidel
        connection without delay whose producer, earlier in the order, has yet to step at t."""
        rank = {n: r for r, n in enumerate(self.order)}
        return not any(ln.dst == i and ln.delay == 0 and self.gauss_seidel and rank[ln.src] < rank[i]
                       and self._nxt[ln.src] == t for ln in self._links)

    def _output_at(self, i: int, t: int, due: bool) -> bool:
        """Whether node i's newest publication ended by tick t is in its history. Lazy
        stepping may have skipped fetching it: a node still due at t, which is not the one
        that raised, is then asked for it now (its outputs are those of that step)."""
        node, hist = self.nodes[i], self.history[i]
        if node.jitter or not self.lazy:          # fetched after every step
            return True
        first_end = node.offset or node.step
        if t < first_end:                         # no step ended yet: the initial outputs
            return True
        end = node.offset + (t - node.offset) // node.step * node.step
        if any(stamp == end for stamp, _ in hist):
            return True
        if not due or i == self._raised_in or end != t:
            return False
        try:
            hist.append((t, node.slave.get_outputs()))
        except (Exception, KeyboardInterrupt):   # a failed instance refuses: the row is not known
            return False
        return True

    def _inputs_at(self, i: int, t: int) -> list:
        """The inputs node i reads at tick t (as the loop gathers them)."""
        values = [0.0] * len(self.nodes[i].inputs)
        for q, delay, picks in self.in_groups[i]:
            while len(q) > 1 and q[1][0] <= t - delay:
                q.popleft()
            for dst_pos, src_pos in picks:
                values[dst_pos] = q[0][1][src_pos]
        return values

    def run(self, progress=None) -> None:
        """Step everything to the stop time. Exceptions propagate; what was recorded stays.

        The loop body is written out (no per-input method calls, bound methods and static
        data looked up once): it is the master's whole per-step cost. Its results are
        checked bit for bit against stored results of the plain version (tests/test_bench.py).
        """
        nodes, order, stop = self.nodes, self.order, self.stop
        # fetch outputs only where somebody reads them (reads.py); set inputs only when changed
        reads = ReadPlan(nodes, self._links, stop, self.gauss_seidel, order,
                         [i for i, h in enumerate(self.history) if h is not None], self.record_ticks)
        plan: list = []
        for i in order:
            node = nodes[i]
            slave = node.slave
            at_start = tuple(q for q, use_start in self.out_groups[i] if use_start)
            at_end = tuple(q for q, use_start in self.out_groups[i] if not use_start)
            inputs = tuple((q, delay, tuple(picks)) for q, delay, picks in self.in_groups[i])
            # one producer feeding inputs 0..n-1 from consecutive outputs: a slice of its list
            contiguous = None
            if len(inputs) == 1:
                q, delay, picks = inputs[0]
                dst, src = [d for d, _ in picks], [p for _, p in picks]
                if dst == list(range(len(node.inputs))) and src == list(range(src[0], src[0] + len(src))):
                    contiguous = (q, delay, src[0], src[0] + len(src))
            plan.append(Entry(i=i, node=node, set_inputs=slave.set_inputs, do_step=slave.do_step,
                              get_outputs=slave.get_outputs, inputs=inputs, at_start=at_start, at_end=at_end,
                              n_in=len(node.inputs), events=node.events, step=node.step, offset=node.offset,
                              regular=not node.jitter, hist=self.history[i], contiguous=contiguous,
                              fetch=reads.flags(i) if self.lazy and reads.applies(i) else repeat(1),
                              h=node.step / self.tps,
                              publish_end=tuple(q.append for q in ((self.history[i],) if self.history[i] is not None
                                                                    else ()) + at_end)))
        self._rec_pos = 0
        self._rec_plan = self._record_plan()
        self.compiled = compiled_loop.why_not(self) is None
        if self.compiled:          # the same calls and values, stepped in compiled code
            compiled_loop.run(self, reads, plan, progress)
        else:
            self._loop(plan, progress)
        self.time = stop
        if self.sink is not None:
            self._record(stop + 1)

    def _loop(self, plan, progress) -> None:
        """The stepping loop itself; ``self.time`` is its tick when it raises."""
        stop, tps, steps, applied, lazy = self.stop, self.tps, self.steps, self.applied, self.lazy
        record_ticks, n_record = self.record_ticks, len(self.record_ticks)
        n = len(self.nodes)
        nxt, ev_pos, last_set = [0] * n, [0] * n, [None] * n
        last_head = [None] * n           # per node: the publication its one input slice was last set from
        # what every step needs, unpacked from each node's Entry once per tick (named in Entry)
        hot = [(e.i, e, e.events, e.contiguous, e.set_inputs, e.do_step, e.fetch, e.regular, e.step, e.h)
               for e in plan]
        self._nxt = nxt                  # the nodes still due at the tick where the loop stops (record_stop)
        next_record = record_ticks[0] if self.sink is not None and n_record else stop + 1
        t = 0
        count = 0
        i = -1                                 # the node being stepped (-1: between steps)
        try:
            while t < stop:
                if interrupts.requested:       # Ctrl-C or SIGTERM under the CLI: stop between steps
                    i = -1
                    raise KeyboardInterrupt
                for i, e, events, contiguous, set_inputs, do_step, fetch, regular, step, h in hot:
                    if nxt[i] != t:
                        continue
                    if events:
                        k = ev_pos[i]
                        while k < len(events) and events[k][0] <= t:
                            _, var, value = events[k]
                            e.node.slave.set_value(var, value)
                            last_set[i] = None          # an event may have set a connected input
                            k += 1
                        ev_pos[i] = k
                    if contiguous is not None:
                        q, delay, a, b = contiguous
                        limit = t - delay
                        while len(q) > 1 and q[1][0] <= limit:
                            q.popleft()
                        head = q[0]
                        if head is last_head[i] and last_set[i] is not None and lazy:
                            values = None            # the publication set last time: the same values, bit for bit
                        else:
                            values = head[1][a:b]
                            last_head[i] = head
                    else:
                        values = [0.0] * e.n_in
                        for q, delay, picks in e.inputs:
                            limit = t - delay
                            while len(q) > 1 and q[1][0] <= limit:
                                q.popleft()
                            o = q[0][1]
                            for dst_pos, src_pos in picks:
                                values[dst_pos] = o[src_pos]
                    if values is not None:
                        applied[i] = values
                        # equal and non-zero means the same bits (0.0 == -0.0, NaN != NaN)
                        if values != last_set[i] or 0.0 in values or not lazy:
                            set_inputs(values)
                            last_set[i] = values
                    if regular and t >= e.offset:         # t is on the node's grid: offset + k step
                        t_end = t + step
                        if t_end > stop:
                            t_end = stop
                            do_step(t / tps, (t_end - t) / tps)
                        else:
                            do_step(t / tps, h)           # h = step / tps, the same float
                    else:
                        t_end = self._next_point(e.node, t)
                        do_step(t / tps, (t_end - t) / tps)
                    steps[i] += 1
                    if not next(fetch):                   # nobody reads this publication
                        nxt[i] = t_end
                        continue
                    o = e.get_outputs()
                    published = (t_end, o)
                    for append in e.publish_end:
                        append(published)
                    if e.at_start:
                        published = (t, o)
                        for q in e.at_start:
                            q.append(published)
                    nxt[i] = t_end
                i = -1                                 # between steps again
                t_new = min(nxt)
                if next_record < t_new:
                    self._record(t_new)
                    next_record = record_ticks[self._rec_pos] if self._rec_pos < n_record else stop + 1
                t = t_new
                count += 1
                if progress is not None and count % 2000 == 0:
                    progress(t / stop)
        except BaseException:
            self.time = t
            self._raised_in = i
            raise
