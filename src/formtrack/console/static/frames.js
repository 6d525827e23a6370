// The server's binary state messages (FTS1, docs/console.md), decoded for the page.
//
// A state is {header, n, data, saturated}:
//   header     the frame's JSON header: seq, t, state, m, dm, target, n, e_tilde, delta_norm,
//              worst, worst_error, timing, event
//   data       Float32Array(n * FIELDS), robot-major [x, y, theta, zx*, zy*, ex, ey, w_right, w_left]
//              (wheels NaN for point robots)
//   saturated  Uint8Array(n), 1 where a robot's wheels were at their limit

export const FIELDS = 9;
export const X = 0, Y = 1, TH = 2, ZX = 3, ZY = 4, EX = 5, EY = 6, WR = 7, WL = 8;

const MAGIC = [0x46, 0x54, 0x53, 0x31]; // "FTS1"
const LITTLE_ENDIAN = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;
const utf8 = new TextDecoder("utf-8", { fatal: true });

/** Decode one binary state message (an ArrayBuffer); throws Error naming what is wrong. */
export function decodeState(buffer) {
  if (!(buffer instanceof ArrayBuffer) || buffer.byteLength < 8) {
    throw new Error("state frame: shorter than its 8-byte prefix");
  }
  const bytes = new Uint8Array(buffer);
  for (let i = 0; i < 4; i++) {
    if (bytes[i] !== MAGIC[i]) throw new Error("state frame: does not start with FTS1");
  }
  const view = new DataView(buffer);
  const h = view.getUint32(4, true);
  if (8 + h > buffer.byteLength) {
    throw new Error(`state frame: header of ${h} bytes overruns ${buffer.byteLength} bytes`);
  }
  const header = JSON.parse(utf8.decode(bytes.subarray(8, 8 + h)));
  const n = header.n | 0;
  const start = (8 + h + 3) & ~3; // the header is zero-padded to a multiple of 4 bytes
  const count = n * FIELDS;
  if (start + 4 * count + n > buffer.byteLength) {
    throw new Error(`state frame: ${buffer.byteLength} bytes cannot hold ${n} robots`);
  }
  let data;
  if (LITTLE_ENDIAN) {
    data = new Float32Array(buffer, start, count);
  } else {
    data = new Float32Array(count);
    for (let i = 0; i < count; i++) data[i] = view.getFloat32(start + 4 * i, true);
  }
  const saturated = new Uint8Array(buffer, start + 4 * count, n);
  return { header, n, data, saturated };
}
