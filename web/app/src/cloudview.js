// A tile's point cloud (GetTileCloud, Draco) in 3-D with orbit controls.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';

export class CloudView {
  constructor(container) {
    this.container = container;
    // preserveDrawingBuffer: the browser test reads the drawn pixels back.
    this.renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(1);
    this.renderer.setClearColor(0x000000);
    container.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(60, 1, 0.1, 5000);
    this.camera.up.set(0, 0, 1);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.addEventListener('change', () => this.render());
    this.loader = new DRACOLoader();
    this.loader.setDecoderPath('/draco/');
    this.loader.setDecoderConfig({ type: 'wasm' });
    this.points = null;
    new ResizeObserver(() => this.resize()).observe(container);
  }

  resize() {
    const w = this.container.clientWidth || 1;
    const h = this.container.clientHeight || 1;
    this.renderer.setSize(w, h, false);
    this.renderer.domElement.style.width = '100%';
    this.renderer.domElement.style.height = '100%';
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  // Decodes and shows `buffer` (positions: map frame minus the tile origin). Resolves with the
  // number of points once drawn.
  show(buffer) {
    return new Promise((resolve, reject) => {
      this.loader.parse(buffer, (geometry) => {
        if (this.points) {
          this.scene.remove(this.points);
          this.points.geometry.dispose();
        }
        const colour = geometry.getAttribute('color');
        const hasColour = !!colour;
        if (colour) {
          // Draco stores 8-bit colours; the loader hands them over as floats 0..255.
          const a = colour.array;
          let max = 0;
          for (let i = 0; i < a.length; i++) if (a[i] > max) max = a[i];
          if (max > 1) {
            for (let i = 0; i < a.length; i++) a[i] /= 255;
            colour.needsUpdate = true;
          }
        }
        const material = new THREE.PointsMaterial({ size: 2, sizeAttenuation: false, vertexColors: hasColour, color: hasColour ? 0xffffff : 0x88ccff });
        this.points = new THREE.Points(geometry, material);
        this.scene.add(this.points);
        geometry.computeBoundingSphere();
        const s = geometry.boundingSphere;
        this.controls.target.copy(s.center);
        this.camera.position.copy(s.center).add(new THREE.Vector3(-0.9 * s.radius, -1.3 * s.radius, 0.8 * s.radius));
        this.camera.near = Math.max(0.01, s.radius / 1000);
        this.camera.far = s.radius * 20;
        this.camera.updateProjectionMatrix();
        this.controls.update();
        this.resize();
        resolve(geometry.getAttribute('position').count);
      }, reject);
    });
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }

  // Pixels not the background (the browser test's check that something was drawn).
  drawnPixels() {
    const c = this.renderer.domElement;
    const tmp = document.createElement('canvas');
    tmp.width = c.width;
    tmp.height = c.height;
    const g = tmp.getContext('2d');
    g.drawImage(c, 0, 0);
    const d = g.getImageData(0, 0, tmp.width, tmp.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 30) n++;
    return n;
  }
}
