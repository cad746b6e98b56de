"""One IISPH step with Akinci surface tension and adaptive dt (Algorithm 1 of the seed paper, Liu,
Ye, Ban, Wang: "Surface Tension Fluid Simulation with Adapting Time Steps").

`Simulation.step` reads like the paper: neighbours, density, non-pressure forces, time step,
pressure solve, integration. Each stage is one pass from passes.py; this file only orchestrates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baker import emitters, passes, timestep
from baker.boundary import BoundarySet, build_boundary, lattice_sum_w
from baker.errors import SceneError
from baker.grid import NeighbourGrid, Neighbours, neighbour_pairs
from baker.moving import Walls
from baker.scene import Scene
from baker.sources import initial_fluid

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
        }


@dataclass
class FluidState:
    """Everything the next step reads; a checkpoint stores exactly this."""

    x: np.ndarray  # (N,3) m
    v: np.ndarray  # (N,3) m/s
    p: np.ndarray  # (N,) Pa, the last solve's pressures (IISPH warm start)
    a_p: np.ndarray  # (N,3) m/s^2, the last step's pressure acceleration (force bound)
    ids: np.ndarray  # (N,) uint32, stable particle ids
    t: float = 0.0
    steps: int = 0
    removed: int = 0
    next_id: int = 0  # the id the next emitted particle gets (ids are never reused)
    emitted: tuple[int, ...] = ()  # layers each emitter has emitted (its phase; emitters.py)

    def permute(self, order: np.ndarray) -> None:
        """Apply one permutation to every per-particle array."""
        for name in ("x", "v", "p", "a_p", "ids"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[order]))

    def arrays(self) -> dict[str, np.ndarray]:
        return {"x": self.x, "v": self.v, "p": self.p, "a_p": self.a_p, "ids": self.ids}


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
        self.nozzles = emitters.build_nozzles(s)
        if self.state is None:
            x, v = initial_fluid(s, self.scene_dir, self.boundary)
            n = len(x)
            self.state = FluidState(
                x=x,
                v=v,
                p=np.zeros(n),
                a_p=np.zeros((n, 3)),
                ids=np.arange(n, dtype=np.uint32),
                next_id=n,
                emitted=(0,) * len(self.nozzles),
            )
        # Boundary particles at the state's time (moving ones re-posed every step).
        self.walls = Walls(self.boundary, self.rho0, self.h, self.state.t)
        # Akinci's cohesion and curvature coefficients: as given, or from sigma (baker/tension.py),
        # and the spline cohesion acts along.
        tension = s.fluid.surface_tension
        self.cohesion, self.curvature = tension.coefficients(self.rho0, self.h)
        self.cohesion_spline = tension.cohesion_spline
        # The capillary bound's omega_c (1/s; timestep.py), from the rest lattice: computed once.
        self.omega_capillary = timestep.capillary_frequency(
            self.cohesion,
            self.curvature,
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
        s, st, h, m = self.scene, self.state, self.h, self.mass
        remaining = target_time - st.t
        order, nb = self._neighbours(st.x)
        st.permute(order)  # cell order: neighbours sit close in memory
        walls = self.walls.particles

        rho = passes.density(st.x, walls, m, h, nb)
        normals = (
            passes.surface_normals(rho, m, self.mu, nb)
            if self.curvature > 0
            else np.zeros_like(st.x)
        )
        a_np = passes.nonpressure_acceleration(
            st.x,
            st.v,
            rho,
            normals,
            walls,
            m,
            self.rho0,
            h,
            s.fluid.viscosity,
            self.cohesion,
            self.curvature,
            self.gravity,
            nb,
            self.cohesion_spline == "density",
        )

        v_max = float(np.sqrt((st.v**2).sum(axis=1).max())) if len(st.x) else 0.0
        # A moving boundary particle, too, moves less than the CFL fraction of h in a step.
        v_max = max(v_max, self.walls.max_speed(st.t, st.t + min(remaining, s.time_step.dt_max)))
        a_tot = a_np + st.a_p
        a_max = float(np.sqrt((a_tot**2).sum(axis=1).max())) if len(st.x) else 0.0
        size = timestep.choose(
            s.time_step, h, v_max, a_max, remaining, self.omega_capillary, self.omega_viscous
        )
        dt = size.dt

        v_adv, p, iterations, error = self._solve_pressure(rho, a_np, dt, walls, nb)
        a_p = passes.pressure_acceleration(p, rho, walls, m, nb)
        x_start = st.x
        st.x, st.v = passes.integrate(st.x, v_adv, a_p, dt)
        if self.nozzles:
            # The fluid still in a spout moves at the flow speed (emitters.in_spout).
            held, v_flow = emitters.in_spout(self.nozzles, x_start)
            st.x[held] = x_start[held] + dt * v_flow[held]
            st.v[held] = v_flow[held]
        # Before removal: a blown-up state flings particles out of the domain in one step.
        speed_after = float(np.sqrt((st.v**2).sum(axis=1).max())) if len(st.x) else 0.0
        # The last step of a frame is remaining / 1 exactly: land on the frame time, not near it.
        t_end = target_time if dt >= remaining * (1 - 1e-12) else st.t + dt
        if self.walls.moves:
            self.walls.move_to(t_end)  # in place: `walls` now holds the end pose
        kept_out = 0
        if self.boundary.count:
            free = st.x
            st.x, st.v = passes.keep_out_of_solids(
                st.x, x_start, st.v, walls, COLLISION_GAP * s.spacing, nb
            )
            # The pressure solve should keep fluid out; this counts what the net had to catch.
            kept_out = int((st.x != free).any(axis=1).sum())
        st.p, st.a_p = p, a_p
        removed = self._remove_outside_domain()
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
        )

    def _solve_pressure(self, rho, a_np, dt, walls, nb):
        """IISPH: predict advection, then relaxed Jacobi on the pressure Poisson equation."""
        st, m, solver = self.state, self.mass, self.scene.solver
        n = len(st.x)
        if n == 0:
            return st.v.copy(), np.zeros(0), 0, 0.0
        v_adv, d_ii, grad_sum, grad_sq = passes.predict_advection(st.v, a_np, rho, walls, m, dt, nb)
        rho_adv, a_ii = passes.predict_density(v_adv, d_ii, rho, walls, m, dt, nb)
        p = 0.5 * st.p  # warm start (Ihmsen 2014)
        iterations, error = 0, math.inf
        while iterations < solver.max_iterations:
            dij_pj, c = passes.sum_dij_pj(m * p / (rho * rho), p, d_ii, dt, nb)
            p, err = passes.pressure_jacobi(
                p,
                rho,
                rho_adv,
                a_ii,
                dij_pj,
                c,
                grad_sum,
                grad_sq,
                m,
                self.rho0,
                dt,
                solver.relaxation,
                nb,
            )
            iterations += 1
            error = float(err.sum()) / n
            if iterations >= solver.min_iterations and error <= solver.max_density_error:
                break
        return v_adv, p, iterations, error

    def _emit(self, t_end: float) -> None:
        """Append the layers the emitters release by t_end, with ids after every id given."""
        st = self.state
        x, v, st.emitted = emitters.emit(self.nozzles, st.emitted, t_end)
        n = len(x)
        if n == 0:
            return
        st.x = np.concatenate([st.x, x])
        st.v = np.concatenate([st.v, v])
        st.p = np.concatenate([st.p, np.zeros(n)])
        st.a_p = np.concatenate([st.a_p, np.zeros((n, 3))])
        st.ids = np.concatenate([st.ids, np.arange(st.next_id, st.next_id + n, dtype=np.uint32)])
        st.next_id += n

    def _remove_outside_domain(self) -> int:
        st = self.state
        inside = np.all((st.x > self.domain_min) & (st.x < self.domain_max), axis=1)
        gone = int(len(inside) - inside.sum())
        if gone:
            for name, arr in st.arrays().items():
                setattr(st, name, np.ascontiguousarray(arr[inside]))
            st.removed += gone
        return gone

    def _neighbours(self, x: np.ndarray) -> tuple[np.ndarray, Neighbours]:
        """The cell order of `x` and the fluid-fluid and fluid-boundary lists of x in that order."""
        grid = NeighbourGrid(x, self.h)
        ff = neighbour_pairs(grid.sorted_points, grid, self.h)
        fb = self.walls.pairs(grid.sorted_points)
        return grid.order, Neighbours(ff, fb)

    def fluid_density(self) -> np.ndarray:
        """Densities of the current state (for tests and diagnostics), in particle order."""
        order, nb = self._neighbours(self.state.x)
        rho = passes.density(self.state.x[order], self.walls.particles, self.mass, self.h, nb)
        out = np.empty_like(rho)
        out[order] = rho
        return out
