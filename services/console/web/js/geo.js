// @ts-check
/**
 * Local East-North-Up metres to WGS84 through the map origin (the same transform as
 * planners/geo.py's pymap3d.enu2geodetic): ENU -> ECEF about the origin, then ECEF -> geodetic.
 * @module geo
 */

const A = 6378137.0; // WGS84 semi-major axis, m
const F = 1 / 298.257223563;
const E2 = F * (2 - F);
const RAD = Math.PI / 180;

/**
 * @typedef {{lat_deg: number, lon_deg: number, alt_m?: number}} Origin
 */

/**
 * @param {number} lat @param {number} lon @param {number} h radians, radians, metres
 * @returns {[number, number, number]}
 */
function toEcef(lat, lon, h) {
  const s = Math.sin(lat);
  const n = A / Math.sqrt(1 - E2 * s * s);
  return [(n + h) * Math.cos(lat) * Math.cos(lon), (n + h) * Math.cos(lat) * Math.sin(lon),
    (n * (1 - E2) + h) * s];
}

/**
 * WGS84 of a local point.
 * @param {number} east @param {number} north metres from the origin
 * @param {Origin} origin
 * @param {number} [up]
 * @returns {{lat: number, lon: number, alt: number}} degrees, degrees, metres
 */
export function enuToWgs84(east, north, origin, up = 0) {
  const lat0 = origin.lat_deg * RAD;
  const lon0 = origin.lon_deg * RAD;
  const [x0, y0, z0] = toEcef(lat0, lon0, origin.alt_m ?? 0);
  const sl = Math.sin(lat0), cl = Math.cos(lat0), so = Math.sin(lon0), co = Math.cos(lon0);
  const x = x0 - so * east - sl * co * north + cl * co * up;
  const y = y0 + co * east - sl * so * north + cl * so * up;
  const z = z0 + cl * north + sl * up;
  const lon = Math.atan2(y, x);
  const p = Math.hypot(x, y);
  let lat = Math.atan2(z, p * (1 - E2));
  let h = 0;
  for (let i = 0; i < 6; i++) {
    const s = Math.sin(lat);
    const n = A / Math.sqrt(1 - E2 * s * s);
    h = p / Math.cos(lat) - n;
    lat = Math.atan2(z, p * (1 - E2 * n / (n + h)));
  }
  return { lat: lat / RAD, lon: lon / RAD, alt: h };
}

/**
 * "39.750812° N, 30.481912° E"
 * @param {{lat: number, lon: number}} p
 */
export function formatLatLon(p) {
  const ns = p.lat >= 0 ? "N" : "S";
  const ew = p.lon >= 0 ? "E" : "W";
  return `${Math.abs(p.lat).toFixed(6)}° ${ns}, ${Math.abs(p.lon).toFixed(6)}° ${ew}`;
}

/**
 * Whether two maps share one local frame (same origin, or both without one).
 * @param {Origin | null | undefined} a @param {Origin | null | undefined} b
 */
export function sameFrame(a, b) {
  if (!a || !b) return !a && !b;
  return a.lat_deg === b.lat_deg && a.lon_deg === b.lon_deg && (a.alt_m ?? 0) === (b.alt_m ?? 0);
}
