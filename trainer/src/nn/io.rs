//! Checkpoints in the safetensors format: named `f32` tensors plus string metadata.

use anyhow::{Context, Result, bail};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use std::collections::HashMap;
use std::path::Path;

/// A named tensor to save: name, shape, values.
pub type Named<'a> = (String, Vec<usize>, &'a [f32]);
/// A named tensor to load into.
pub type NamedMut<'a> = (String, Vec<usize>, &'a mut [f32]);

/// Writes the tensors and metadata to `path` (atomically: a temp file, then rename).
pub fn save(path: &Path, tensors: &[Named<'_>], metadata: HashMap<String, String>) -> Result<()> {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, _, data)| data.iter().flat_map(|x| x.to_le_bytes()).collect())
        .collect();
    let views = tensors
        .iter()
        .zip(&bytes)
        .map(|((name, shape, _), b)| {
            Ok((name.clone(), TensorView::new(Dtype::F32, shape.clone(), b)?))
        })
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let out = safetensors::serialize(views, Some(metadata))?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, out).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

/// A checkpoint file read into memory.
#[derive(Debug)]
pub struct Checkpoint {
    bytes: Vec<u8>,
    path: String,
}

impl Checkpoint {
    pub fn open(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path)
            .with_context(|| format!("reading checkpoint {}", path.display()))?;
        SafeTensors::deserialize(&bytes)
            .with_context(|| format!("{} is not a safetensors file", path.display()))?;
        Ok(Self {
            bytes,
            path: path.display().to_string(),
        })
    }

    /// The string metadata stored with the tensors.
    pub fn metadata(&self) -> Result<HashMap<String, String>> {
        let (_, meta) = SafeTensors::read_metadata(&self.bytes)?;
        Ok(meta.metadata().clone().unwrap_or_default())
    }

    /// Fills every named slice from the tensor of that name, checking dtype and shape.
    pub fn load_into(&self, targets: Vec<NamedMut<'_>>) -> Result<()> {
        let st = SafeTensors::deserialize(&self.bytes)?;
        for (name, shape, dst) in targets {
            let view = st
                .tensor(&name)
                .with_context(|| format!("{}: no tensor {name}", self.path))?;
            if view.dtype() != Dtype::F32 || view.shape() != shape.as_slice() {
                bail!(
                    "{}: tensor {name} is {:?} {:?}, expected F32 {:?}",
                    self.path,
                    view.dtype(),
                    view.shape(),
                    shape
                );
            }
            for (d, chunk) in dst.iter_mut().zip(view.data().chunks_exact(4)) {
                *d = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_shape_check() {
        let dir = std::env::temp_dir().join(format!("nn-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.safetensors");
        let a = vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        let meta = HashMap::from([("k".to_string(), "v".to_string())]);
        save(&path, &[("a".into(), vec![2, 3], &a)], meta).unwrap();
        let ck = Checkpoint::open(&path).unwrap();
        assert_eq!(ck.metadata().unwrap()["k"], "v");
        let mut b = vec![0.0f32; 6];
        ck.load_into(vec![("a".into(), vec![2, 3], &mut b)])
            .unwrap();
        assert_eq!(a, b);
        let err = ck
            .load_into(vec![("a".into(), vec![3, 2], &mut b)])
            .unwrap_err();
        assert!(err.to_string().contains("expected F32 [3, 2]"), "{err}");
        assert!(
            ck.load_into(vec![("missing".into(), vec![1], &mut b[..1])])
                .is_err()
        );
    }
}
