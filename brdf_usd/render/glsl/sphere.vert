#version 330
// A quad (two triangles) over the sphere's silhouette only, u_extent in NDC: pixels outside it
// keep the cleared background and cost nothing.
uniform vec2 u_extent;
void main() {
    int i = gl_VertexID % 6;
    vec2 p = vec2((i == 1 || i == 2 || i == 4) ? 1.0 : -1.0, (i == 2 || i >= 4) ? 1.0 : -1.0);
    gl_Position = vec4(p * u_extent, 0.0, 1.0);
}
