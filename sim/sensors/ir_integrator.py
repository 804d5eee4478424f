"""`ir_direct`: the Mitsuba integrator of the active-stereo IR images.

Camera paths follow delta (specular) bounces - glass refracting or reflecting
(Fresnel-sampled), thin sheets, mirrors - up to `max_depth`, and at the first
non-delta surface gather the projector's direct light exactly (it is a delta
emitter: one deterministic sample) plus a uniform, unshadowed ambient irradiance
(`ambient`: weak room IR, which carries no pattern), then stop. Shadow rays pass
glass on a straight line, attenuated by each interface's Fresnel transmission
1 - F(cos, 1.5) (thin sheets: their own null transmission), up to
`shadow_layers` interfaces; anything else blocks them. With `glass_scatter` > 0
each glass interface on the camera path also reflects that share of the
projector's direct light diffusely (dust and smudges: the pattern on the glass
itself), and passes on the rest.

Why not `path`/`volpath`: a point projector seen through refracting glass is a
caustic (light -> glass -> wall -> glass -> camera) that unidirectional path
tracing never finds, so walls behind a dielectric pane would be black; and the
diffuse inter-reflections of the dots, which carry no pattern, arrive as sampling
noise that spoils subpixel matching at a few samples per pixel. The straight
shadow ray ignores the lateral shift of a slab (a few mm) and the focusing of
curved glass; dots behind glassware land where they would without it, and the
cameras still see them through the refracting glass.

Needs a JIT variant (llvm_*/cuda_*): a Python integrator under scalar_* is called
once per sample.
"""

from __future__ import annotations

# module level, not inside register(): @dr.syntax recompiles the methods against
# their module's globals. Importing mitsuba sets no variant.
import drjit as dr
import mitsuba as mi

_REGISTERED: set[str] = set()
GLASS_IOR = 1.5


def register() -> str:
    """Register `ir_direct` with the current Mitsuba variant (idempotent); returns its name."""
    variant = mi.variant()
    if variant in _REGISTERED:
        return "ir_direct"

    class IRDirectIntegrator(mi.SamplingIntegrator):
        def __init__(self, props):
            super().__init__(props)
            self.max_depth = int(props.get("max_depth", 8))
            self.shadow_layers = int(props.get("shadow_layers", 6))
            self.ambient = float(props.get("ambient", 0.0))  # irradiance of the ambient IR
            self.glass_scatter = float(props.get("glass_scatter", 0.0))  # diffuse albedo of glass

        @dr.syntax
        def _transmittance(self, scene, si, target, active):
            """Straight-line transmittance from `si` to the point `target` through glass."""
            trans = mi.Float(1.0)
            ray = si.spawn_ray_to(target)
            alive = mi.Bool(active)
            layer = mi.UInt32(0)
            while dr.hint(alive, max_iterations=self.shadow_layers, label="ir_shadow"):
                hit = scene.ray_intersect(ray, alive)
                alive &= hit.is_valid()
                bsdf = hit.bsdf(ray)
                null = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Null)
                glass = mi.has_flag(bsdf.flags(), mi.BSDFFlags.DeltaTransmission)
                fresnel = mi.fresnel(dr.abs(dr.dot(hit.n, ray.d)), mi.Float(GLASS_IOR))[0]
                sheet = dr.mean(bsdf.eval_null_transmission(hit, alive & null))
                t = dr.select(null, sheet, dr.select(glass, 1.0 - fresnel, 0.0))
                trans = dr.select(alive, trans * t, trans)
                alive &= (null | glass) & (trans > 0)
                layer += 1
                # more layers than followed: blocked
                trans = dr.select(alive & (layer >= self.shadow_layers), 0.0, trans)
                alive &= layer < self.shadow_layers
                ray = hit.spawn_ray_to(target)
            return trans

        @dr.syntax
        def sample(self, scene, sampler, ray, medium=None, active=True):
            ctx = mi.BSDFContext()
            ray = mi.Ray3f(ray)
            throughput = mi.Spectrum(1.0)
            result = mi.Spectrum(0.0)
            active = mi.Bool(active)
            depth = mi.UInt32(0)
            while dr.hint(active, max_iterations=self.max_depth, label="ir_direct"):
                si = scene.ray_intersect(ray, active)
                active &= si.is_valid()
                bsdf = si.bsdf(ray)
                gather = active & ~mi.has_flag(bsdf.flags(), mi.BSDFFlags.Delta)
                # dust on glass (glass_scatter > 0): a Lambertian share of the projector's light
                # at each glass interface; dielectrics transmit by DeltaTransmission, thin sheets by Null
                passes = (mi.has_flag(bsdf.flags(), mi.BSDFFlags.DeltaTransmission)
                          | mi.has_flag(bsdf.flags(), mi.BSDFFlags.Null))
                dusty = active & ~gather & passes & (self.glass_scatter > 0)
                shaded = gather | dusty
                # the projector: a delta emitter, so its one sample is exact
                ds, weight = scene.sample_emitter_direction(si, sampler.next_2d(shaded), False, shaded)
                lit = shaded & (ds.pdf > 0)
                value = dr.select(gather, bsdf.eval(ctx, si, si.to_local(ds.d), lit & gather),
                                  (self.glass_scatter / dr.pi) * dr.abs(dr.dot(si.n, ds.d)))
                t = self._transmittance(scene, si, ds.p, lit)
                result += dr.select(lit, throughput * value * weight * t, 0.0)
                # ambient IR: unshadowed uniform irradiance on the first diffuse surface
                result += dr.select(gather, throughput * bsdf.eval_diffuse_reflectance(si, gather)
                                    * (self.ambient / dr.pi), 0.0)
                throughput *= dr.select(dusty, 1.0 - self.glass_scatter, 1.0)
                active &= ~gather
                bs, w = bsdf.sample(ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
                throughput *= w
                depth += 1
                active &= dr.any(w != 0) & (depth < self.max_depth)
                ray = si.spawn_ray(si.to_world(bs.wo))
            return result, mi.Bool(True), []

        def aov_names(self):
            return []

        def to_string(self):
            return f"IRDirectIntegrator[max_depth={self.max_depth}]"

    mi.register_integrator("ir_direct", lambda props: IRDirectIntegrator(props))
    _REGISTERED.add(variant)
    return "ir_direct"
