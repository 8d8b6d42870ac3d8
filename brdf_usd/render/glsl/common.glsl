// Shared constants and helpers. Local shading frame: normal = +z, directions point away.
const float PI = 3.14159265358979;
const float INV_PI = 0.318309886183791;
const float HALF_PI = 1.5707963267949;

float pow5(float x) {
    float x2 = x * x;
    return x2 * x2 * x;
}

// sin^2 of the angle between a unit vector and +z, accurate near +z (1 - z^2 cancels badly).
float sin2_z(vec3 v) {
    return dot(v.xy, v.xy);
}

// Orthonormal basis around a unit normal (Duff et al. 2017, "Building an orthonormal basis,
// revisited"); brdf_usd.render.scene.onb is the same construction in numpy.
void onb(vec3 n, out vec3 t, out vec3 b) {
    float s = n.z >= 0.0 ? 1.0 : -1.0;
    float a = -1.0 / (s + n.z);
    float c = n.x * n.y * a;
    t = vec3(1.0 + s * n.x * n.x * a, s * c, -s * n.x);
    b = vec3(c, s + n.y * n.y * a, -n.y);
}
