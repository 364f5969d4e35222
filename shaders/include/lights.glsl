// Up to MAX_LIGHTS lights in one std140 uniform block, packed on the CPU from the numpy
// structured dtype cbm.viewer.lights.BLOCK_DTYPE (the renderer checks the sizes agree).  Directional
// lights come first, point lights after them: the shading loops visit each kind in its own loop,
// because a per-light branch on the kind costs both sides on SIMD rasterisers such as llvmpipe.
// MAX_LIGHTS is injected as a #define by the renderer.

struct Light {
    vec4 vector;  // directional: (unit direction toward the light, 0); point: (position, 1); world space
    vec4 rgb;     // rgb: colour * intensity (linear); a: unused
};

layout(std140) uniform Lights {
    Light u_lights[MAX_LIGHTS];
    int u_light_count;        // all lights
    int u_directional_count;  // lights [0, u_directional_count) are directional, the rest point lights
};

// for (i in [first, last)) over lights.  It counts down a separate variable so that i is not a plain
// induction variable: Mesa's NIR would otherwise bound the trip count by the array's MAX_LIGHTS and
// unroll every iteration of a small loop, making one light cost as much as sixteen on llvmpipe.
#define FOR_LIGHTS(i, first, last) \
    for (int i = (first), lights_left_ = (last) - (first); lights_left_ > 0; --lights_left_, i = (last) - lights_left_)

// Every light added to sum by a model's per-light function, one loop per kind of light, each light
// as the file's models are evaluated at it (within_fit: none below the lowest light fitted):
//     void light_fn(T data, int i, vec3 l, vec3 rgb, inout S sum)
// is called with the light's index i in the block, l = (lu, lv, lz), the unit vector toward it in
// the orthonormal frame tbn
// (point lights seen from the fragment's v_world, surface.glsl), and rgb = light_rgb.  What the
// model needs of its texel travels in the one value data (a struct when it is several values):
// GLSL 330 macros take no variadic arguments.  Directional lights and point lights have loops of
// their own because a per-light branch on the kind costs both sides on SIMD rasterisers (llvmpipe).
// data and tbn appear in both loops: pass values or side-effect-free expressions.
// A statement: SUM_LIGHTS(ptm_light, PtmTexel(a, b), sum, tbn);
#define SUM_LIGHTS(light_fn, data, sum, tbn) \
    FOR_LIGHTS(light_, 0, u_directional_count) { \
        vec4 seen_ = within_fit(directional_in_frame(light_, tbn), u_lowest_lz); \
        light_fn(data, light_, seen_.xyz, seen_.w * light_rgb(light_), sum); \
    } \
    FOR_LIGHTS(light_, u_directional_count, u_light_count) { \
        vec4 seen_ = within_fit(point_in_frame(light_, v_world, tbn), u_lowest_lz); \
        light_fn(data, light_, seen_.xyz, seen_.w * light_rgb(light_), sum); \
    }

uniform float u_lowest_lz;  // lz of the lowest light the file was fitted to (Model.lowest_light_z); 0: none

// Where a model is evaluated for light from the unit vector l, and how much of it arrives (xyz, w):
// below `lowest` (lz of the lowest light fitted) it is raised to that elevation at its own azimuth
// and dimmed by lz / lowest, zero at the horizon; at or above it, l itself and 1 (within_fit).
vec4 within_fit(vec3 l, float lowest) {
    if (l.z >= lowest) return vec4(l, 1.0);
    float r = max(length(l.xy), 1e-12);
    return vec4(l.xy * (sqrt(max(1.0 - lowest * lowest, 0.0)) / r), lowest, max(l.z, 0.0) / max(lowest, 1e-12));
}

// Light i (directional) in the orthonormal frame tbn: (lu, lv, lz) of the unit vector toward it.
vec3 directional_in_frame(int i, mat3 tbn) {
    return u_lights[i].vector.xyz * tbn;
}

// Light i (point) seen from the surface point `world`, in the frame tbn.
vec3 point_in_frame(int i, vec3 world, mat3 tbn) {
    return normalize(u_lights[i].vector.xyz - world) * tbn;
}

vec3 light_rgb(int i) {
    return u_lights[i].rgb.rgb;
}
