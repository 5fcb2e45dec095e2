// Reflection and refraction at a smooth interface (thesis 2.1, Algorithm 1; 4.6): the directions,
// the exact dielectric Fresnel reflectance (Schlick's approximation as an option), total internal
// reflection and Beer-Lambert absorption inside a medium. Float64 twin: glvol/reference/optics.py.
//
// Conventions: d is the unit direction of the incident ray, n the unit normal of the interface
// facing the incident side (dot(d, n) < 0; callers flip an outward normal for a ray leaving a
// body), eta = n_incident / n_transmitted. The reflected and transmitted weights are R and 1 - R
// of the incident weight: they sum to it (energy is conserved with absorption off); the n^2
// scaling of radiance across an interface cancels for a ray that leaves the medium it entered.
// Reads defines: none.
#ifndef GLVOL_OPTICS_GLSL
#define GLVOL_OPTICS_GLSL

// Mirror direction of d about n.
vec3 reflectDirection(vec3 d, vec3 n) {
    return d - 2.0 * dot(d, n) * n;
}

// sin^2 of the transmitted angle for cosI = -dot(d, n) in [0, 1]; above 1: total internal reflection.
float transmittedSine2(float cosI, float eta) {
    return eta * eta * max(1.0 - cosI * cosI, 0.0);
}

// Snell's law: the transmitted direction, or false under total internal reflection (sin^2 > 1).
bool refractDirection(vec3 d, vec3 n, float eta, out vec3 t) {
    float cosI = clamp(-dot(d, n), 0.0, 1.0);
    float sin2T = transmittedSine2(cosI, eta);
    t = vec3(0.0);
    if (sin2T > 1.0) return false;
    float cosT = sqrt(1.0 - sin2T);
    t = normalize(eta * d + (eta * cosI - cosT) * n);
    return true;
}

// Unpolarized reflectance of a dielectric interface, exact (the mean of the s and p Fresnel
// equations): 1 under total internal reflection.
float fresnelDielectric(float cosI, float eta) {
    cosI = clamp(cosI, 0.0, 1.0);
    float sin2T = transmittedSine2(cosI, eta);
    if (sin2T >= 1.0) return 1.0;
    float cosT = sqrt(1.0 - sin2T);
    // With n_i = eta, n_t = 1 (only the ratio matters).
    float rs = (eta * cosI - cosT) / (eta * cosI + cosT);
    float rp = (cosI - eta * cosT) / (cosI + eta * cosT);
    return 0.5 * (rs * rs + rp * rp);
}

// Schlick's approximation R0 + (1 - R0)(1 - c)^5, c the cosine on the optically thinner side (the
// transmitted angle when the ray leaves the denser medium): 1 under total internal reflection.
float fresnelSchlick(float cosI, float eta) {
    cosI = clamp(cosI, 0.0, 1.0);
    float r0 = (eta - 1.0) / (eta + 1.0);
    r0 *= r0;
    float c = cosI;
    if (eta > 1.0) {
        float sin2T = transmittedSine2(cosI, eta);
        if (sin2T >= 1.0) return 1.0;
        c = sqrt(1.0 - sin2T);
    }
    float m = 1.0 - c;
    return r0 + (1.0 - r0) * m * m * m * m * m;
}

// Transmittance of a path of length L (mm) through a medium of absorption coefficients sigma (1/mm).
vec3 beerLambert(vec3 sigma, float L) {
    return exp(-sigma * max(L, 0.0));
}

#endif
