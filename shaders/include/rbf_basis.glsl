// The RBF's shared basis and its interpolation at a light, for rbf.glsl and the per-light pass
// rbf_lit.frag.  The capture's light directions, the PCA mean and its components are one RGB32F
// texture (rbf_basis: row 0 the directions, row 1 the mean, row 2 + p component p; a column per
// node).  RBF_LIGHTS (and RBF_BILINEAR, RBF_RESOLUTION) are injected by the renderer.

uniform sampler2D rbf_basis;
uniform float u_rbf_sigma;  // Gaussian width, chord distance between unit vectors

vec3 rbf_row(int row, int light) {
    return texelFetch(rbf_basis, ivec2(light, row), 0).rgb;
}

#if defined(RBF_BILINEAR)
// relight's bilinear type: the nodes an RBF_RESOLUTION x RBF_RESOLUTION grid over an octahedral map
// of the light turned 45 degrees, interpolated bilinearly (cbm.fitting.models.rbf_basis.grid_weights):
// out = the weighted sum of value_at(data, node) at the four nodes around the unit light l.
#define RBF_INTERPOLATE(value_at, data, l, out) \
    { \
        float s_ = abs(l.x) + abs(l.y) + abs(l.z); \
        float last_ = float(RBF_RESOLUTION - 1); \
        float x_ = ((l.x + l.y) / s_ + 1.0) * 0.5 * last_; \
        float y_ = ((l.y - l.x) / s_ + 1.0) * 0.5 * last_; \
        int sx_ = clamp(int(floor(x_)), 0, RBF_RESOLUTION - 2); \
        int sy_ = clamp(int(floor(y_)), 0, RBF_RESOLUTION - 2); \
        float dx_ = x_ - float(sx_); \
        float dy_ = y_ - float(sy_); \
        int i_ = sx_ + sy_ * RBF_RESOLUTION; \
        out = (1.0 - dx_) * (1.0 - dy_) * value_at(data, i_) + dx_ * (1.0 - dy_) * value_at(data, i_ + 1) \
            + (1.0 - dx_) * dy_ * value_at(data, i_ + RBF_RESOLUTION) \
            + dx_ * dy_ * value_at(data, i_ + RBF_RESOLUTION + 1); \
    }
#else
// relight's renormalised Gaussian weights of the capture's lights at the unit vector l
// (cbm.fitting.models.rbf.light_weights): out = sum of w_i value_at(data, i) / sum of the w_i kept.
#define RBF_INTERPOLATE(value_at, data, l, out) \
    { \
        float inv_ = 1.0 / (u_rbf_sigma * u_rbf_sigma); \
        float total_ = 0.0; \
        float nearest_ = 1e30; \
        for (int i_ = 0; i_ < RBF_LIGHTS; ++i_) { \
            vec3 d_ = l - rbf_row(0, i_); \
            float d2_ = dot(d_, d_); \
            total_ += exp(-d2_ * inv_); \
            nearest_ = min(nearest_, d2_); \
        } \
        vec3 sum_ = vec3(0.0); \
        float kept_ = 0.0; \
        for (int i_ = 0; i_ < RBF_LIGHTS; ++i_) { \
            vec3 d_ = l - rbf_row(0, i_); \
            float d2_ = dot(d_, d_); \
            /* far from every light the weights underflow: the nearest light alone */ \
            float w_ = total_ > 0.0 ? exp(-d2_ * inv_) / total_ : (d2_ == nearest_ ? 1.0 : 0.0); \
            if (w_ <= 0.001) continue; /* relight's cut of the normalised weights */ \
            sum_ += w_ * value_at(data, i_); \
            kept_ += w_; \
        } \
        out = sum_ / kept_; \
    }
#endif
