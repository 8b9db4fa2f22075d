//! glTF documents for tests: a buffer with views and accessors, GLB
//! containers and PNG images, written by the tests themselves.

use std::path::{Path, PathBuf};

/// Accumulates a glTF binary buffer with its views and accessors.
#[derive(Default)]
pub struct Buf {
    pub data: Vec<u8>,
    pub views: Vec<String>,
    pub accessors: Vec<String>,
}

impl Buf {
    pub fn view(&mut self, bytes: &[u8]) -> usize {
        while self.data.len() % 4 != 0 {
            self.data.push(0);
        }
        let off = self.data.len();
        self.data.extend_from_slice(bytes);
        self.views.push(format!(r#"{{"buffer":0,"byteOffset":{off},"byteLength":{}}}"#, bytes.len()));
        self.views.len() - 1
    }
    pub fn floats(&mut self, vals: &[f32], ty: &str, dims: usize) -> usize {
        let bytes: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
        let v = self.view(&bytes);
        self.accessors
            .push(format!(r#"{{"bufferView":{v},"componentType":5126,"count":{},"type":"{ty}"}}"#, vals.len() / dims));
        self.accessors.len() - 1
    }
    pub fn vec3(&mut self, vals: &[[f32; 3]]) -> usize {
        self.floats(&vals.concat(), "VEC3", 3)
    }
    pub fn vec2(&mut self, vals: &[[f32; 2]]) -> usize {
        self.floats(&vals.concat(), "VEC2", 2)
    }
    pub fn indices(&mut self, vals: &[u32]) -> usize {
        let bytes: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
        let v = self.view(&bytes);
        self.accessors
            .push(format!(r#"{{"bufferView":{v},"componentType":5125,"count":{},"type":"SCALAR"}}"#, vals.len()));
        self.accessors.len() - 1
    }
    /// A whole .gltf document whose buffer is `uri`, plus `rest` (JSON
    /// members without the leading comma).
    pub fn gltf(&self, uri: &str, rest: &str) -> String {
        format!(
            r#"{{"asset":{{"version":"2.0"}},"buffers":[{{"uri":"{uri}","byteLength":{}}}],"bufferViews":[{}],"accessors":[{}],{rest}}}"#,
            self.data.len(),
            self.views.join(","),
            self.accessors.join(",")
        )
    }
    /// Write `name.gltf` and its `name.bin` into `dir`.
    pub fn write(&self, dir: &Path, name: &str, rest: &str) -> PathBuf {
        std::fs::write(dir.join(format!("{name}.bin")), &self.data).unwrap();
        let p = dir.join(format!("{name}.gltf"));
        std::fs::write(&p, self.gltf(&format!("{name}.bin"), rest)).unwrap();
        p
    }
}

/// A .glb from JSON text and a BIN chunk.
pub fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while b.len() % 4 != 0 {
        b.push(0);
    }
    let total = 12 + 8 + j.len() + 8 + b.len();
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&b);
    out
}

/// An RGBA8 PNG of `w` x `h` texels, rows from the top.
pub fn png_rgba(w: u32, h: u32, texels: &[[u8; 4]]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(png::ColorType::Rgba);
        e.set_depth(png::BitDepth::Eight);
        e.write_header().unwrap().write_image_data(&texels.concat()).unwrap();
    }
    out
}
