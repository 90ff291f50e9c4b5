// Loads a .glb with three.js's GLTFLoader (and its MeshoptDecoder, for
// EXT_meshopt_compression) under Node, as a web viewer would, and prints
// what it built as one JSON line: every Points / Mesh / InstancedMesh with
// its vertex, index and instance counts, attribute names, and the world
// positions (Y-up, node transforms applied) of the vertices (or instances)
// whose indices follow the file name.
// usage: node three_load.mjs FILE.glb [INDEX ...]
import { readFile } from 'node:fs/promises';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { MeshoptDecoder } from 'three/examples/jsm/libs/meshopt_decoder.module.js';

const [file, ...picks] = process.argv.slice(2);
const bytes = await readFile(file);
const data = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
const loader = new GLTFLoader();
loader.setMeshoptDecoder(MeshoptDecoder);
const gltf = await new Promise((resolve, reject) => loader.parse(data, '', resolve, reject));
gltf.scene.updateMatrixWorld(true);
const objects = [];
gltf.scene.traverse((o) => {
  if (!o.geometry) return;
  const g = o.geometry;
  const pos = g.attributes.position;
  const v = new THREE.Vector3();
  const m = new THREE.Matrix4();
  const at = picks.map((s) => {
    const i = Number(s);
    if (o.isInstancedMesh) {
      o.getMatrixAt(i, m);
      v.setFromMatrixPosition(m);
    } else {
      v.fromBufferAttribute(pos, i);
    }
    v.applyMatrix4(o.matrixWorld);
    return [i, v.x, v.y, v.z];
  });
  objects.push({
    type: o.isInstancedMesh ? 'InstancedMesh' : o.isPoints ? 'Points' : o.isMesh ? 'Mesh' : o.type,
    vertices: pos.count,
    indices: g.index ? g.index.count : 0,
    instances: o.isInstancedMesh ? o.count : 0,
    attributes: Object.keys(g.attributes).sort(),
    at,
  });
});
console.log(JSON.stringify({ file, objects }));
