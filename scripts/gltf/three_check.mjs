// Reads a run's materials.glb with three.js's GLTFLoader (npm three, pinned in package.json),
// as a web viewer would, and checks what the viewer gets against what the run published and
// against the capture's known up axis:
//   - materials: per object of materials.json, three's material has the roughness, specular
//     (specularIntensity), IOR and emission written, vertex colours on, and emitters do not
//     reflect (specularIntensity 0, black base colour);
//   - vertex colours: the `color` attribute equals albedo.ply's albedo_r/g/b per vertex;
//   - up: in three's world (after the file's node transforms) the capture's up axis
//     (--world-up, known from how the sequence was made, not read from the file) is +Y, and
//     the floor object's (--floor-object) area-weighted normal is +Y within 2 degrees;
//   - camera: the first camera is the capture's view (materials.json "view"): vertical fov,
//     aspect ratio, height above the origin and pitch as the pose says, upright (+Y up).
// Exits 1 when a check fails. --strip rotation|camera removes the root rotation or the
// cameras from the file before loading (CI's negative controls: the checks must then fail
// for a capture whose up is not +y).
//
// Usage: node scripts/gltf/three_check.mjs RUN_DIR --world-up +z --floor-object 1 [--strip X]
import fs from "node:fs";
import path from "node:path";
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

function parseArgs(raw) {
  // `--key=value` is `--key value` (so that `--world-up=-y` reads as an axis).
  const argv = raw.flatMap((x) => (x.startsWith("--") && x.includes("=") ? [x.slice(0, x.indexOf("=")), x.slice(x.indexOf("=") + 1)] : [x]));
  const a = { dir: null, worldUp: null, floor: null, strip: null };
  for (let i = 0; i < argv.length; i++) {
    const k = argv[i];
    if (k === "--world-up") a.worldUp = argv[++i];
    else if (k === "--floor-object") a.floor = Number(argv[++i]);
    else if (k === "--strip") a.strip = argv[++i];
    else if (!a.dir) a.dir = k;
    else throw new Error(`unexpected argument ${k}`);
  }
  if (!a.dir || !a.worldUp || a.floor === null) {
    console.error("usage: node three_check.mjs RUN_DIR --world-up AXIS --floor-object ID [--strip rotation|camera]");
    process.exit(2);
  }
  return a;
}

function axisVector(s) {
  const m = /^([+-]?)([xyz])$/i.exec(s.trim());
  if (!m) throw new Error(`--world-up ${s}: one of +x -x +y -y +z -z`);
  const v = new THREE.Vector3();
  v.setComponent("xyz".indexOf(m[2].toLowerCase()), m[1] === "-" ? -1 : 1);
  return v;
}

// The GLB with its JSON chunk edited by `edit(doc)` (for the negative controls).
function editGlb(bytes, edit) {
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const jsonLen = dv.getUint32(12, true);
  const doc = JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + jsonLen)));
  edit(doc);
  let text = new TextEncoder().encode(JSON.stringify(doc));
  const pad = (4 - (text.length % 4)) % 4;
  text = Uint8Array.from([...text, ...Array(pad).fill(0x20)]);
  const rest = bytes.subarray(20 + jsonLen);
  const out = new Uint8Array(20 + text.length + rest.length);
  out.set(bytes.subarray(0, 12));
  const odv = new DataView(out.buffer);
  odv.setUint32(8, out.length, true);
  odv.setUint32(12, text.length, true);
  out.set(bytes.subarray(16, 20), 16);
  out.set(text, 20);
  out.set(rest, 20 + text.length);
  return out;
}

// albedo.ply's per-vertex albedo_r/g/b (binary little-endian, as matfusion writes it).
function readPlyAlbedo(file) {
  const buf = fs.readFileSync(file);
  const end = buf.indexOf("end_header\n");
  const header = buf.subarray(0, end).toString("latin1").split("\n");
  const sizes = { float: 4, uchar: 1, int: 4, uint: 4, double: 8 };
  let count = 0;
  const props = [];
  let inVertex = false;
  for (const line of header) {
    const w = line.trim().split(/\s+/);
    if (w[0] === "element") {
      inVertex = w[1] === "vertex";
      if (inVertex) count = Number(w[2]);
    } else if (w[0] === "property" && inVertex) {
      props.push({ type: w[1], name: w[2] });
    }
  }
  let stride = 0;
  const offset = {};
  for (const p of props) {
    offset[p.name] = stride;
    stride += sizes[p.type];
  }
  const body = end + "end_header\n".length;
  const out = new Float32Array(3 * count);
  for (let i = 0; i < count; i++) {
    ["albedo_r", "albedo_g", "albedo_b"].forEach((n, c) => {
      out[3 * i + c] = buf.readFloatLE(body + i * stride + offset[n]);
    });
  }
  return out;
}

const failures = [];
function check(ok, what) {
  if (!ok) failures.push(what);
  console.log(`${ok ? "ok  " : "FAIL"} ${what}`);
}
const close = (a, b, tol) => Math.abs(a - b) <= tol * Math.max(1, Math.abs(b));

async function main() {
  const a = parseArgs(process.argv.slice(2));
  const json = JSON.parse(fs.readFileSync(path.join(a.dir, "materials.json"), "utf8"));
  let bytes = new Uint8Array(fs.readFileSync(path.join(a.dir, "materials.glb")));
  if (a.strip === "rotation") bytes = editGlb(bytes, (d) => delete d.nodes[0].rotation);
  else if (a.strip === "camera")
    bytes = editGlb(bytes, (d) => {
      delete d.cameras;
      d.nodes = d.nodes.filter((n) => n.camera === undefined);
      d.nodes[0].children = [1];
    });
  else if (a.strip) throw new Error(`--strip ${a.strip}: rotation or camera`);
  const ab = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
  const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(ab, "", resolve, reject));
  const scene = gltf.scene;
  scene.updateMatrixWorld(true);
  console.log(`three.js r${THREE.REVISION}: ${a.dir}/materials.glb${a.strip ? ` (stripped: ${a.strip})` : ""}`);

  // Materials, by the names the exporter gives them.
  const meshes = [];
  scene.traverse((o) => o.isMesh && meshes.push(o));
  const byName = new Map(meshes.map((m) => [m.material.name, m]));
  let matOk = true;
  let colourOk = true;
  const albedo = readPlyAlbedo(path.join(a.dir, "albedo.ply"));
  for (const o of json.objects) {
    const name = o.name ?? `object ${o.id}`;
    const m = byName.get(name);
    if (!m) {
      matOk = false;
      console.log(`  no material named ${name}`);
      continue;
    }
    const mat = m.material;
    const bad = [];
    if (o.emitter) {
      const e = o.emission ?? [0, 0, 0];
      const got = mat.emissive.toArray().map((v) => v * mat.emissiveIntensity);
      if (!got.every((v, c) => close(v, e[c], 1e-4))) bad.push(`emission ${got} for ${e}`);
      if (mat.specularIntensity !== 0) bad.push(`emitter specularIntensity ${mat.specularIntensity}`);
      if (mat.color.r + mat.color.g + mat.color.b !== 0) bad.push("emitter base colour not black");
    } else {
      const rough = o.diffuse_only ? 1 : o.roughness;
      const spec = o.diffuse_only ? 0 : o.specular;
      if (!close(mat.roughness, rough, 1e-6)) bad.push(`roughness ${mat.roughness} for ${rough}`);
      if (!close(mat.specularIntensity ?? -1, spec, 1e-6)) bad.push(`specular ${mat.specularIntensity} for ${spec}`);
      if (!close(mat.ior ?? -1, 1.7887885, 1e-6)) bad.push(`ior ${mat.ior}`);
      if (mat.metalness !== 0) bad.push(`metalness ${mat.metalness}`);
      if (!mat.vertexColors) bad.push("vertex colours off");
    }
    if (bad.length) {
      matOk = false;
      console.log(`  ${name}: ${bad.join("; ")}`);
    }
    const col = m.geometry.getAttribute("color");
    if (!col || col.count * 3 !== albedo.length) {
      colourOk = false;
      continue;
    }
    for (let i = 0; i < col.count && colourOk; i++) {
      for (let c = 0; c < 3; c++) {
        const want = Math.min(1, Math.max(0, albedo[3 * i + c]));
        if (Math.abs(col.getComponent(i, c) - want) > 1e-6) {
          colourOk = false;
          console.log(`  ${name}: vertex ${i} colour ${col.getComponent(i, c)} for albedo ${want}`);
        }
      }
    }
  }
  check(matOk, `materials of ${json.objects.length} objects read as written`);
  check(colourOk, `vertex colours equal albedo.ply (${albedo.length / 3} vertices)`);

  // Up: the root's transform takes the capture's up to +Y, and the floor lies level.
  const root = scene.children[0];
  const worldUp = axisVector(a.worldUp);
  const upInThree = worldUp.clone().applyQuaternion(root.getWorldQuaternion(new THREE.Quaternion()));
  check(upInThree.distanceTo(new THREE.Vector3(0, 1, 0)) < 1e-5, `the capture's ${a.worldUp} is three's +Y (got ${upInThree.toArray().map((v) => v.toFixed(4))})`);
  const floorName = json.objects.find((o) => o.id === a.floor)?.name ?? `object ${a.floor}`;
  const floor = byName.get(floorName);
  let tilt = NaN;
  if (floor) {
    const pos = floor.geometry.getAttribute("position");
    const idx = floor.geometry.getIndex();
    const n = new THREE.Vector3();
    const [p0, p1, p2] = [new THREE.Vector3(), new THREE.Vector3(), new THREE.Vector3()];
    for (let t = 0; t < idx.count; t += 3) {
      p0.fromBufferAttribute(pos, idx.getX(t)).applyMatrix4(floor.matrixWorld);
      p1.fromBufferAttribute(pos, idx.getX(t + 1)).applyMatrix4(floor.matrixWorld);
      p2.fromBufferAttribute(pos, idx.getX(t + 2)).applyMatrix4(floor.matrixWorld);
      n.add(p1.clone().sub(p0).cross(p2.clone().sub(p0)));
    }
    tilt = (n.normalize().angleTo(new THREE.Vector3(0, 1, 0)) * 180) / Math.PI;
  }
  check(tilt < 2, `the floor (${floorName}) faces +Y (tilt ${tilt.toFixed(2)} degrees)`);

  // Camera: the capture's view.
  const v = json.view;
  const cam = gltf.cameras[0];
  check(!!v && !!cam && cam.isPerspectiveCamera, `the first camera is a perspective camera (${gltf.cameras.length} cameras)`);
  if (v && cam && cam.isPerspectiveCamera) {
    const k = v.intrinsics;
    const yfov = (2 * Math.atan(k.height / (2 * k.fy)) * 180) / Math.PI;
    const aspect = k.width / k.fx / (k.height / k.fy);
    check(close(cam.fov, yfov, 1e-5) && close(cam.aspect, aspect, 1e-5), `fov ${cam.fov.toFixed(3)} deg, aspect ${cam.aspect.toFixed(4)} as the intrinsics`);
    const m = v.camera_to_world; // row-major, OpenCV axes
    const centre = new THREE.Vector3(m[3], m[7], m[11]);
    const fwdCv = new THREE.Vector3(m[2], m[6], m[10]);
    const upCv = new THREE.Vector3(-m[1], -m[5], -m[9]);
    const pos = cam.getWorldPosition(new THREE.Vector3());
    const dir = cam.getWorldDirection(new THREE.Vector3());
    const camUp = new THREE.Vector3(0, 1, 0).applyQuaternion(cam.getWorldQuaternion(new THREE.Quaternion()));
    check(close(pos.length(), centre.length(), 1e-5) && close(pos.y, centre.dot(worldUp), 1e-4), `camera at height ${pos.y.toFixed(3)} (pose: ${centre.dot(worldUp).toFixed(3)} along ${a.worldUp})`);
    check(close(dir.y, fwdCv.dot(worldUp), 1e-4), `camera pitch as the pose (forward.y ${dir.y.toFixed(4)})`);
    check(close(camUp.y, upCv.dot(worldUp), 1e-4) && camUp.y > 0.5, `camera upright (up.y ${camUp.y.toFixed(4)})`);
  }
  if (failures.length) {
    console.log(`${failures.length} check(s) failed`);
    process.exit(1);
  }
  console.log("all three.js checks passed");
}

main().catch((e) => {
  console.error(e);
  process.exit(1);
});
