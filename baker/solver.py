"""One IISPH step with Akinci surface tension and adaptive dt (Algorithm 1 of the seed paper, Liu,
Ye, Ban, Wang: "Surface Tension Fluid Simulation with Adapting Time Steps").

`Simulation.step` reads like the paper: neighbours, density, non-pressure forces, time step,
pressure solve, integration. Each stage is one pass from passes.py; this file only orchestrates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from baker import arrays, emitters, implicit_tension, passes, timestep, wetting
from baker.boundary import BoundarySet, build_boundary, lattice_sum_w
from baker.errors import SceneError
from baker.grid import NeighbourGrid, Neighbours, neighbour_pairs
from baker.moving import Walls
from baker.scene import Scene
from baker.sources import initial_fluid_sources
from baker.timestep import StepSize

# Collision safety net (passes.keep_out_of_solids): the nearest a particle may come to a boundary
# surface, in particle spacings. Fluid at rest sits about one spacing from it.
COLLISION_GAP = 0.5


@dataclass
class StepStats:
    t: float  # s, time after the step
    dt: float  # s
    iterations: int
    density_error: float  # mean relative density error of the last iteration
    v_max: float  # m/s, used for the CFL bound
    a_max: float  # m/s^2, used for the force bound
    n: int  # fluid particles after the step
    cfl_bound: float  # s
    force_bound: float  # s
    removed: int  # particles that left the domain in this step
    speed_after: float  # m/s, fastest particle after the step, those removed included
    capillary_bound: float  # s, time_step.capillary / omega_c (inf when off)
    viscous_bound: float  # s, time_step.viscous / omega_v (inf when off)
    kept_out: int = 0  # particles the collision safety net moved back out of a boundary
    dt_limit: str = ""  # what set dt (timestep.LIMITS)

    def as_json(self) -> dict:
        def num(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "t": self.t,
            "dt": self.dt,
            "iterations": self.iterations,
            "density_error": self.density_error,
            "v_max": self.v_max,
            "a_max": self.a_max,
            "n": self.n,
            "cfl_bound": num(self.cfl_bound),
            "force_bound": num(self.force_bound),
            "capillary_bound": num(self.capillary_bound),
            "viscous_bound": num(self.viscous_bound),
            "removed": self.removed,
            "kept_out": self.kept_out,
            "dt_limit": self.dt_limit,
        }


class Field(NamedTuple):
    """One per-particle array of the fluid state."""

    name: str  # the FluidState attribute and the checkpoint's array
    dtype: type
    shape: tuple[int, ...]  # of one particle's value
    frame: str | None  # its argument of Cache.write_frame; None: only the checkpoint keeps it


# Every per-particle array of the fluid state, declared once: the grid sort permutes them, emission
# appends to them, removal filters them, a checkpoint stores them and a frame writes those it names.
PARTICLE_FIELDS = (
    Field("x", np.float64, (3,), "position"),  # m
    Field("v", np.float64, (3,), "velocity"),  # m/s
    Field("p", np.float64, (), None),  # Pa, the last solve's pressures (IISPH warm start)
    Field("a_p", np.float64, (3,), None),  # m/s^2, the last step's pressure acceleration
    Field("ids", np.uint32, (), "ids"),  # stable particle ids (never reused)
    Field("age", np.float64, (), "age"),  # s since the particle entered the scene
    # The fluid.source it started in, or len(fluid.source) + the index of the emitter it left.
    Field("source", np.int32, (), "source"),
)


def _zeros(n: int) -> dict[str, np.ndarray]:
    """Every per-particle array of n particles, zero."""
    return {f.name: np.zeros((n, *f.shape), f.dtype) for f in PARTICLE_FIELDS}


@dataclass
class FluidState:
    """Everything the next step reads; a checkpoint stores exactly this. The arrays are those of
    PARTICLE_FIELDS (units there)."""

    x: np.ndarray
    v: np.ndarray
    p: np.ndarray
    a_p: np.ndarray
    ids: np.ndarray
    age: np.ndarray
    source: np.ndarray
    t: float = 0.0
    steps: int = 0
    removed: int = 0
    next_id: int = 0  # the id the next emitted particle gets (ids are never reused)
    emitted: tuple[int, ...] = ()  # layers each emitter has emitted (its phase; emitters.py)

    @classmethod
    def start(
        cls, x: np.ndarray, v: np.ndarray, emitters: int, source: np.ndarray | None = None
    ) -> FluidState:
        """The state at t = 0 of fluid at x moving at v from the given sources (None: 0): ids
        0..N-1, every other array zero."""
        state = cls(**_zeros(0), emitted=(0,) * emitters)
        state.append(x, v, source)
        return state

    def permute(self, order: np.ndarray, x: np.ndarray | None = None) -> None:
        """Apply one permutation to every per-particle array (a parallel gather); `x`: the
        positions already in that order (the grid's sorted points), not gathered again."""
        for f in PARTICLE_FIELDS:
            if f.name == "x" and x is not None:
                self.x = x
            else:
                setattr(self, f.name, arrays.take_rows(getattr(self, f.name), order))

    def keep(self, which: np.ndarray) -> None:
        """Keep only the particles where `which` is true, in order."""
        self._take(which)

    def _take(self, index: np.ndarray) -> None:
        for f in PARTICLE_FIELDS:
            setattr(self, f.name, np.ascontiguousarray(getattr(self, f.name)[index]))

    def append(self, x: np.ndarray, v: np.ndarray, source: np.ndarray | None = None) -> None:
        """Add particles at x moving at v from `source` (None: 0), with the next ids, age 0 and
        every other array zero."""
        n = len(x)
        new = _zeros(n)
        new.update(x=x, v=v, ids=np.arange(self.next_id, self.next_id + n, dtype=np.uint32))
        if source is not None:
            new["source"] = np.asarray(source, np.int32).reshape(n)
        for f in PARTICLE_FIELDS:
            setattr(self, f.name, np.concatenate([getattr(self, f.name), new[f.name]]))
        self.next_id += n

    def arrays(self) -> dict[str, np.ndarray]:
        """Every per-particle array by name (what a checkpoint stores)."""
        return {f.name: getattr(self, f.name) for f in PARTICLE_FIELDS}

    def frame_arrays(self) -> dict[str, np.ndarray]:
        """The arrays a frame file holds, by Cache.write_frame's argument names."""
        return {f.frame: getattr(self, f.name) for f in PARTICLE_FIELDS if f.frame}


def _check_bound(ts, name: str, omega: float, what: str, remedy: str) -> None:
    """SceneError when the adaptive step's bound time_step.NAME / omega is below dt_min (every
    step would count as unstable)."""
    factor = getattr(ts, name)
    if ts.mode == "adaptive" and factor > 0 and omega > 0:
        bound = factor / omega
        if bound < ts.dt_min:
            raise SceneError(
                None,
                f"time_step.{name}",
                f"the {name} bound ({bound:.3g} s {what}) is below time_step.dt_min "
                f"({ts.dt_min:g} s), so every step would count as unstable: {remedy}",
            )


@dataclass
class Simulation:
    scene: Scene
    scene_dir: Path
    state: FluidState | None = None  # a resumed state; None: fill the scene's sources
    boundary: BoundarySet = field(init=False)

    def __post_init__(self) -> None:
        s = self.scene
        self.h = s.support_radius
        self.rho0 = s.fluid.rest_density
        # Mass from the lattice sum, so that fluid at rest on the lattice reads exactly rho0.
        self.mass = self.rho0 / lattice_sum_w(s.spacing, self.h)
        self.mu = s.fluid.surface_tension.normal_scale or self.h
        self.gravity = np.array(s.scene.gravity, float)
        self.domain_min = np.array(s.scene.domain.min, float)
        self.domain_max = np.array(s.scene.domain.max, float)
        self.boundary = build_boundary(s, self.scene_dir)
        self.nozzles = emitters.build_emitters(s, self.scene_dir)
        if self.state is None:
            x, v, source = initial_fluid_sources(s, self.scene_dir, self.boundary)
            self.state = FluidState.start(x, v, len(self.nozzles), source)
        # Boundary particles at the state's time (moving ones re-posed every step).
        self.walls = Walls(self.boundary, self.rho0, self.h, self.state.t)
        # Akinci's cohesion and curvature coefficients: as given, or from sigma (baker/tension.py),
        # and the spline cohesion acts along.
        tension = s.fluid.surface_tension
        self.cohesion, self.curvature = tension.coefficients(self.rho0, self.h)
        self.cohesion_spline = tension.cohesion_spline
        # Implicit tension (baker/implicit_tension.py) needs no capillary bound.
        self.implicit_tension = tension.solver == "implicit"
        self.tension_iterations = 0  # the last step's conjugate-gradient iterations, all solves
        self.wets = bool(np.any(self.boundary.contact_angle >= 0.0))
        self.pins = bool(np.any(self.boundary.pinning > 0.0))
        self.line_area = wetting.line_area(s.spacing, self.h)
        # The thin sheet's tension on wetting solids (passes.thin_sheet_edge), N/m; off (0)
        # unless wetting.SHEET_TENSION is set (an experiment: docs/method.md, "Wetting").
        self.sheet_sigma = (
            wetting.SHEET_TENSION * s.fluid.surface_tension.model_sigma(self.rho0, self.h)
            if self.wets
            else 0.0
        )
        self.upper_colour = wetting.upper_colour(s.spacing, self.h)
        self.sheet_line_tension = wetting.sheet_line_tension(s.spacing, self.h)
        self._check_bounds()

    @property
    def constants(self) -> passes.Constants:
        """The scalars the passes read, from this simulation's attributes at the time of the call
        (so that a bench may change one, such as gravity, between steps)."""
        s = self.scene
        return passes.Constants(
            m=float(self.mass),
            rho0=float(self.rho0),
            h=float(self.h),
            mu=float(self.mu),
            nu=float(s.fluid.viscosity),
            cohesion=float(self.cohesion),
            curvature=float(self.curvature),
            density_spline=self.cohesion_spline == "density",
            gravity=tuple(float(g) for g in self.gravity),
            relaxation=float(s.solver.relaxation),
            line_area=float(self.line_area),
            morris=s.fluid.viscosity_form == "morris",
            sheet_sigma=float(self.sheet_sigma),
            upper_colour=float(self.upper_colour),
            sheet_line_tension=float(self.sheet_line_tension),
        )

    def _check_bounds(self) -> None:
        """omega_c and omega_v of the capillary and viscous bounds (timestep.py), computed once;
        SceneError where either bound is below dt_min."""
        s = self.scene
        # The capillary bound's omega_c (1/s; timestep.py), from the rest lattice: computed once;
        # 0 (no bound) where the tension is implicit.
        self.omega_capillary = timestep.capillary_frequency(
            0.0 if self.implicit_tension else self.cohesion,
            0.0 if self.implicit_tension else self.curvature,
            self.mass,
            self.rho0,
            self.h,
            self.mu,
            s.spacing,
            self.cohesion_spline,
        )
        # The viscous bound's omega_v (1/s; timestep.py): the largest of the fluid viscosity and
        # the boundary frictions times the rest lattice's fastest viscous decay rate.
        nu_max = max([s.fluid.viscosity] + [b.friction for b in s.boundary])
        self.omega_viscous = nu_max * timestep.viscous_rate(self.mass, self.rho0, self.h, s.spacing)
        _check_bound(
            s.time_step,
            "capillary",
            self.omega_capillary,
            "for this surface tension and particle size",
            "lower dt_min or the surface tension coefficients",
        )
        _check_bound(
            s.time_step,
            "viscous",
            self.omega_viscous,
            f"for viscosity or friction {nu_max:g} m^2/s at this particle size",
            "lower dt_min, the viscosity or friction",
        )

    # -- one step ------------------------------------------------------------------------------

    def step(self, target_time: float) -> StepStats:
        """Advance one step towards `target_time` (the next frame's time), landing on it exactly."""
        st, const = self.state, self.constants
        remaining = target_time - st.t
        grid, nb = self._neighbour_grid(st.x)
        st.permute(grid.order, grid.sorted_points)  # cell order: neighbours sit close in memory
        walls = self.walls.particles

        rho = passes.density(st.x, walls, const, nb)
        normals = (
            passes.surface_normals(rho, const, nb) if self.curvature > 0 else np.zeros_like(st.x)
        )
        if self.wets and self.curvature > 0:
            normals += passes.wall_normal_share(rho, walls, const, nb)
        sheet = self.sheet_sigma > 0
        layer = self._wall_layer(rho, walls, nb) if self.pins or sheet else None
        if self.implicit_tension:
            # The thin sheet's tension is an explicit experiment: it is not in the implicit solve.
            a_np, (v_max, a_max, size) = self._implicit_tension(rho, normals, remaining, walls, nb)
        else:
            a_np = passes.nonpressure_acceleration(st.x, st.v, rho, normals, walls, const, nb)
            if sheet:
                force, wsum = passes.thin_sheet_edge(st.x, rho, layer, walls, const, nb)
                a_np += passes.sheet_edge_share(st.x, force, wsum, const, nb)
            v_max, a_max, size = self._step_size(a_np + st.a_p, remaining)
        dt = size.dt

        v_adv, p, iterations, error = self._solve_pressure(rho, a_np, dt, walls, nb)
        a_p = passes.pressure_acceleration(p, rho, walls, const, nb)
        x_start = st.x
        st.x, st.v = passes.integrate(st.x, v_adv, a_p, dt)
        if self.pins:
            self._pin_contact_lines(x_start, layer, walls, dt, nb)
        if self.nozzles:
            # The fluid still in a spout moves at the flow speed (emitters.in_spout).
            held, v_flow = emitters.in_spout(self.nozzles, x_start, st.t)
            st.x[held] = x_start[held] + dt * v_flow[held]
            st.v[held] = v_flow[held]
        # Before removal: a blown-up state flings particles out of the domain in one step.
        speed_after = _fastest(st.v)
        # The last step of a frame is remaining / 1 exactly: land on the frame time, not near it.
        t_end = target_time if dt >= remaining * (1 - 1e-12) else st.t + dt
        if self.walls.moves:
            self.walls.move_to(t_end)  # in place: `walls` now holds the end pose
        kept_out = self._keep_out(x_start, walls, nb)
        st.p, st.a_p = p, a_p
        removed = self._remove_outside_domain()
        st.age += t_end - st.t  # before emission: what enters at t_end is 0 s old
        if self.nozzles:
            self._emit(t_end)
        st.t = t_end
        st.steps += 1
        return StepStats(
            t=st.t,
            dt=dt,
            iterations=iterations,
            density_error=error,
            v_max=v_max,
            a_max=a_max,
            n=len(st.x),
            cfl_bound=size.cfl_bound,
            force_bound=size.force_bound,
            capillary_bound=size.capillary_bound,
            viscous_bound=size.viscous_bound,
            removed=removed,
            kept_out=kept_out,
            speed_after=speed_after,
            dt_limit=size.limit,
        )

    def _step_size(
        self, accel: np.ndarray, remaining: float, solved: float = 0.0
    ) -> tuple[float, float, StepSize]:
        """v_max and a_max (of `accel`, the acceleration the force bound reads) of the step's
        start (moving boundaries included in v_max; and `solved`, the implicit tension's
        fastest end velocity) and the time step they allow."""
        st, ts = self.state, self.scene.time_step
        # A moving boundary particle, too, moves less than the CFL fraction of h in a step, and
        # so does a moving nozzle while it emits (emitters.max_speed).
        t1 = st.t + min(remaining, ts.dt_max)
        v_max = max(
            _fastest(st.v),
            self.walls.max_speed(st.t, t1),
            emitters.max_speed(self.nozzles, st.t, t1),
            solved,
        )
        a_max = _fastest(accel)
        size = timestep.choose(
            ts, self.h, v_max, a_max, remaining, self.omega_capillary, self.omega_viscous
        )
        return v_max, a_max, size

    def _implicit_tension(self, rho, normals, remaining: float, walls, nb):
        """The non-pressure acceleration with cohesion, curvature and adhesion implicit
        (baker/implicit_tension.py), and (v_max, a_max, StepSize). The force bound reads what
        the explicit step's does (every non-pressure force at the step's start, the tension's
        from the linearisation's pass, and the last pressure acceleration): bounds on less
        (the forces left explicit, or the solved change) shake a settled drop loose or gain
        no steps (docs/method.md, "Implicit surface tension"). The CFL bound also reads the
        solved velocities: a step that would move a particle further is cut to their bound
        and solved again, the linearisation kept. The step's solve is then corrected once,
        linearised about its predicted end (implicit_tension.corrected)."""
        st, const = self.state, self.constants
        untensed = const._replace(cohesion=0.0, curvature=0.0)
        unstuck = walls._replace(adhesion=np.zeros_like(walls.adhesion))
        free = passes.nonpressure_acceleration(st.x, st.v, rho, normals, unstuck, untensed, nb)
        lin, tension = implicit_tension.linearise(st.x, rho, normals, walls, const, nb)
        every = free + tension + st.a_p
        v_max, a_max, size = self._step_size(every, remaining)
        # The last pressure acceleration joins the solve as a known force, so that what the
        # solve filters is the imbalance: a drop at rest under tension and pressure stays at
        # rest, its tension applied as is (docs/method.md, "Implicit surface tension").
        held = free + st.a_p
        change, its = implicit_tension.acceleration(st.v, held, lin, tension, size.dt, nb)
        solved = _fastest(st.v + size.dt * change)
        if solved > v_max:
            cut = self._step_size(every, remaining, solved)
            if cut[2].dt < size.dt:
                v_max, a_max, size = cut
                change, more = implicit_tension.acceleration(st.v, held, lin, tension, size.dt, nb)
                its += more
        # The tension where the step ends: one quasi-Newton step (implicit_tension.corrected).
        wall_normals = (
            passes.wall_normal_share(rho, walls, const, nb)
            if self.wets and self.curvature > 0
            else np.zeros_like(st.x)
        )
        change, more = implicit_tension.corrected(
            change, st.v, held, st.x, rho, wall_normals, walls, const, size.dt, nb
        )
        self.tension_iterations = its + more
        return change - st.a_p, (v_max, a_max, size)

    def _wall_layer(self, rho, walls, nb: Neighbours) -> passes.WallLayer:
        """The liquid's first layer on solids with a contact angle and its share of the contact
        line, at the step's start (what the thin sheet's edge and the hysteresis read)."""
        const = self.constants
        near, wall, first = passes.wall_layer(self.state.x, walls, const, nb)
        line = passes.contact_line(rho, first, wall, const, nb)
        return passes.WallLayer(near, first, wall, line)

    def _pin_contact_lines(self, x_start, layer, walls, dt: float, nb: Neighbours) -> None:
        """The hysteresis' static friction on each wetted patch (baker/wetting.py) on the step's
        end velocities, and the positions moved with the change: the liquid's first layer on
        pinning solids and its share of the line come from the step's start (`layer`)."""
        st, const = self.state, self.constants
        slip, cap, held = passes.wall_slip(x_start, st.v, layer, walls, const, nb)
        dv = passes.footprint_pinning(slip, cap, held, const.m, dt, nb)
        st.v += dv
        st.x += dt * dv

    def _keep_out(self, x_start: np.ndarray, walls, nb: Neighbours) -> int:
        """The collision safety net on the integrated state; how many particles it moved."""
        st = self.state
        if not self.boundary.count:
            return 0
        free = st.x
        st.x, st.v = passes.keep_out_of_solids(
            st.x, x_start, st.v, walls, COLLISION_GAP * self.scene.spacing, nb
        )
        # The pressure solve should keep fluid out; this counts what the net had to catch.
        return arrays.rows_changed(st.x, free)

    def _solve_pressure(self, rho, a_np, dt, walls, nb):
        """IISPH: predict advection, then relaxed Jacobi on the pressure Poisson equation."""
        st, const, solver = self.state, self.constants, self.scene.solver
        n = len(st.x)
        if n == 0:
            return st.v.copy(), np.zeros(0), 0, 0.0
        v_adv, d_ii, grad_sum, grad_sq = passes.predict_advection(
            st.v, a_np, rho, walls, const, dt, nb
        )
        rho_adv, a_ii = passes.predict_density(v_adv, d_ii, rho, walls, const, dt, nb)
        system = passes.PressureSystem(rho, rho_adv, a_ii, grad_sum, grad_sq)
        p = 0.5 * st.p  # warm start (Ihmsen 2014)
        iterations, error = 0, math.inf
        while iterations < solver.max_iterations:
            dij_pj, c = passes.sum_dij_pj(arrays.over_rho2(p, rho, const.m), p, d_ii, dt, nb)
            p, err = passes.pressure_jacobi(p, dij_pj, c, system, const, dt, nb)
            iterations += 1
            error = float(err.sum()) / n
            if iterations >= solver.min_iterations and error <= solver.max_density_error:
                break
        return v_adv, p, iterations, error

    def _emit(self, t_end: float) -> None:
        """Append what the emitters release by t_end, with ids after every id given; its source
        is len(fluid.source) + the emitter's index."""
        st = self.state
        domain = (self.domain_min, self.domain_max)
        new = emitters.emit(self.nozzles, st.emitted, t_end, st.x, self.walls.x, domain)
        st.emitted = new.done
        if len(new.x):
            st.append(new.x, new.v, len(self.scene.fluid.source) + new.emitter)

    def _remove_outside_domain(self) -> int:
        st = self.state
        inside = arrays.inside_box(st.x, self.domain_min, self.domain_max)
        gone = int(len(inside) - inside.sum())
        if gone:
            st.keep(inside)
            st.removed += gone
        return gone

    def _neighbours(self, x: np.ndarray) -> tuple[np.ndarray, Neighbours]:
        """The cell order of `x` and the fluid-fluid and fluid-boundary lists of x in that order."""
        grid, nb = self._neighbour_grid(x)
        return grid.order, nb

    def _neighbour_grid(self, x: np.ndarray) -> tuple[NeighbourGrid, Neighbours]:
        """The grid of `x` (its cell order, x in that order) and the lists in that order."""
        grid = NeighbourGrid(x, self.h)
        ff = neighbour_pairs(grid.sorted_points, grid, self.h)
        fb = self.walls.pairs(grid.sorted_points)
        return grid, Neighbours(ff, fb)

    def fluid_density(self) -> np.ndarray:
        """Densities of the current state (for tests and diagnostics), in particle order."""
        grid, nb = self._neighbour_grid(self.state.x)
        order = grid.order
        rho = passes.density(grid.sorted_points, self.walls.particles, self.constants, nb)
        out = np.empty_like(rho)
        out[order] = rho
        return out


def _fastest(vectors: np.ndarray, plus: np.ndarray | None = None) -> float:
    """The largest norm of the rows of `vectors` (N,3), or of vectors + plus; 0 for none. A norm
    past float range is inf, which the time-step bounds and the stability check report, not a
    NumPy warning; NaN if any row is NaN (arrays.max_norm: NumPy's figure, in parallel)."""
    return arrays.max_norm(vectors, plus)
