//! glTF accessors: buffer-view ranges, every offset and stride checked,
//! floats (normalized integers too) and indices read out.

use super::*;

/// Element layout of an accessor.
#[derive(Clone, Copy)]
struct Layout {
    component: json::accessor::ComponentType,
    normalized: bool,
}

impl Layout {
    fn component_size(&self) -> usize {
        use json::accessor::ComponentType::*;
        match self.component {
            I8 | U8 => 1,
            I16 | U16 => 2,
            U32 | F32 => 4,
        }
    }

    /// Component `bytes` (little endian) as f32, with glTF's normalisation.
    fn value(&self, b: &[u8]) -> f32 {
        use json::accessor::ComponentType::*;
        let n = self.normalized;
        match self.component {
            F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            U8 if n => b[0] as f32 / 255.0,
            U8 => b[0] as f32,
            I8 if n => (b[0] as i8 as f32 / 127.0).max(-1.0),
            I8 => b[0] as i8 as f32,
            U16 if n => u16::from_le_bytes([b[0], b[1]]) as f32 / 65535.0,
            U16 => u16::from_le_bytes([b[0], b[1]]) as f32,
            I16 if n => (i16::from_le_bytes([b[0], b[1]]) as f32 / 32767.0).max(-1.0),
            I16 => i16::from_le_bytes([b[0], b[1]]) as f32,
            U32 if n => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32 / u32::MAX as f32,
            U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        }
    }

    fn index(&self, b: &[u8]) -> Option<u32> {
        use json::accessor::ComponentType::*;
        match self.component {
            U8 => Some(b[0] as u32),
            U16 => Some(u16::from_le_bytes([b[0], b[1]]) as u32),
            U32 => Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            _ => None,
        }
    }
}

fn type_name(t: json::accessor::Type) -> &'static str {
    use json::accessor::Type::*;
    match t {
        Scalar => "SCALAR",
        Vec2 => "VEC2",
        Vec3 => "VEC3",
        Vec4 => "VEC4",
        Mat2 => "MAT2",
        Mat3 => "MAT3",
        Mat4 => "MAT4",
    }
}

impl Ctx<'_> {
    /// The bytes of buffer view `view` from `offset` on, for `count` elements
    /// of `elem` bytes at the view's stride (or `elem` when tightly packed);
    /// every range checked. Returns (bytes, stride).
    pub(super) fn view_range(
        &self,
        view: usize,
        offset: u64,
        count: u64,
        elem: usize,
        packed: bool,
        what: &str,
    ) -> Result<(&[u8], usize), ImportError> {
        let v = self
            .root
            .buffer_views
            .get(view)
            .ok_or_else(|| self.err(format!("{what}: buffer view {view} does not exist")))?;
        let b = v.buffer.value();
        let data = self
            .buffers
            .get(b)
            .ok_or_else(|| self.err(format!("{what}: buffer view {view} uses buffer {b}, which does not exist")))?;
        let vstart = v.byte_offset.map_or(0, |o| o.0);
        let vlen = v.byte_length.0;
        if vstart.checked_add(vlen).is_none_or(|e| e > data.len() as u64) {
            return Err(self.err(format!(
                "{what}: buffer view {view} (offset {vstart}, length {vlen}) lies outside buffer {b} ({} bytes)",
                data.len()
            )));
        }
        let stride = match v.byte_stride {
            Some(s) if !packed => s.0,
            _ => elem,
        };
        if stride < elem {
            return Err(self.err(format!("{what}: byteStride {stride} is smaller than the element size {elem}")));
        }
        if count > 0 {
            let span = (count - 1)
                .checked_mul(stride as u64)
                .and_then(|s| s.checked_add(elem as u64))
                .and_then(|s| s.checked_add(offset));
            if span.is_none_or(|e| e > vlen) {
                return Err(self.err(format!(
                    "{what}: {count} elements of {elem} bytes at stride {stride} from byte {offset} exceed buffer view {view} ({vlen} bytes)"
                )));
            }
        } else if offset > vlen {
            return Err(self.err(format!("{what}: byteOffset {offset} exceeds buffer view {view} ({vlen} bytes)")));
        }
        let start = (vstart + offset) as usize;
        Ok((&data[start..(vstart + vlen) as usize], stride))
    }

    /// Accessor `index` as `count * dims` floats (normalised integers
    /// converted), sparse substitution applied. `dims` must match.
    pub(super) fn read_floats(
        &self,
        index: usize,
        dims: &[usize],
        what: &str,
    ) -> Result<(Vec<f32>, usize), ImportError> {
        let what = format!("{what} (accessor {index})");
        let acc = self.root.accessors.get(index).ok_or_else(|| self.err(format!("{what} does not exist")))?;
        let (Checked::Valid(ty), Checked::Valid(ct)) = (acc.type_, acc.component_type) else {
            return Err(self.err(format!("{what}: invalid type or componentType")));
        };
        let d = ty.multiplicity();
        if !dims.contains(&d)
            || matches!(ty, json::accessor::Type::Mat2 | json::accessor::Type::Mat3 | json::accessor::Type::Mat4)
        {
            return Err(self.err(format!("{what}: type {} is not expected here", type_name(ty))));
        }
        let layout = Layout { component: ct.0, normalized: acc.normalized };
        let count = acc.count.0;
        let cs = layout.component_size();
        let elem = cs * d;
        let mut out = match acc.buffer_view {
            Some(v) => {
                let offset = acc.byte_offset.map_or(0, |o| o.0);
                let (bytes, stride) = self.view_range(v.value(), offset, count, elem, false, &what)?;
                let mut out = Vec::with_capacity(count as usize * d);
                for i in 0..count as usize {
                    let e = &bytes[i * stride..i * stride + elem];
                    out.extend(e.chunks_exact(cs).map(|c| layout.value(c)));
                }
                out
            }
            None => {
                if acc.sparse.is_none() {
                    return Err(self.err(format!("{what}: no bufferView and not sparse")));
                }
                if count > MAX_SPARSE_ONLY {
                    return Err(self.err(format!(
                        "{what}: sparse accessor of {count} elements without a buffer view (at most {MAX_SPARSE_ONLY})"
                    )));
                }
                vec![0.0; count as usize * d]
            }
        };
        if let Some(sp) = &acc.sparse {
            let n = sp.count.0;
            if n > count {
                return Err(self.err(format!("{what}: sparse count {n} exceeds count {count}")));
            }
            let Checked::Valid(ict) = sp.indices.component_type else {
                return Err(self.err(format!("{what}: invalid sparse index componentType")));
            };
            let il = Layout { component: ict.0, normalized: false };
            let isz = il.component_size();
            let (ib, _) = self.view_range(
                sp.indices.buffer_view.value(),
                sp.indices.byte_offset.0,
                n,
                isz,
                true,
                &format!("{what} sparse indices"),
            )?;
            let (vb, _) = self.view_range(
                sp.values.buffer_view.value(),
                sp.values.byte_offset.0,
                n,
                elem,
                true,
                &format!("{what} sparse values"),
            )?;
            for k in 0..n as usize {
                let i = il
                    .index(&ib[k * isz..(k + 1) * isz])
                    .ok_or_else(|| self.err(format!("{what}: sparse indices must be unsigned")))?
                    as usize;
                if i as u64 >= count {
                    return Err(self.err(format!("{what}: sparse index {i} exceeds count {count}")));
                }
                let e = &vb[k * elem..(k + 1) * elem];
                for (j, c) in e.chunks_exact(cs).enumerate() {
                    out[i * d + j] = layout.value(c);
                }
            }
        }
        Ok((out, d))
    }

    /// Index accessor `index` as u32s.
    pub(super) fn read_indices(&self, index: usize, what: &str) -> Result<Vec<u32>, ImportError> {
        let w = format!("{what} (accessor {index})");
        let acc = self.root.accessors.get(index).ok_or_else(|| self.err(format!("{w} does not exist")))?;
        let (Checked::Valid(ty), Checked::Valid(ct)) = (acc.type_, acc.component_type) else {
            return Err(self.err(format!("{w}: invalid type or componentType")));
        };
        use json::accessor::ComponentType::*;
        if ty != json::accessor::Type::Scalar || !matches!(ct.0, U8 | U16 | U32) {
            return Err(self.err(format!("{w}: indices must be SCALAR unsigned bytes, shorts or ints")));
        }
        if acc.sparse.is_some() || acc.buffer_view.is_none() {
            // Rare for indices; read as floats (exact below 2^24).
            let (f, _) = self.read_floats(index, &[1], what)?;
            return Ok(f.into_iter().map(|v| v as u32).collect());
        }
        let layout = Layout { component: ct.0, normalized: false };
        let cs = layout.component_size();
        let count = acc.count.0;
        let view = acc.buffer_view.map(|v| v.value()).unwrap_or(usize::MAX);
        let (bytes, stride) = self.view_range(view, acc.byte_offset.map_or(0, |o| o.0), count, cs, false, &w)?;
        Ok((0..count as usize).filter_map(|i| layout.index(&bytes[i * stride..i * stride + cs])).collect())
    }
}
