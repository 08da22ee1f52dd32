//! A restricted pickle reader: it builds plain values (containers, numbers, strings), inert records of
//! the classes a PyTorch file names, storages and tensors, and executes nothing.
//!
//! Python's `pickle` runs whatever a file names: `REDUCE` calls a callable with arguments, `GLOBAL`
//! imports it. Here `GLOBAL` only yields a name, and a name is accepted only if it is one PyTorch files
//! need: `collections.OrderedDict`, `set` and `frozenset` (built as lists), the tensor and parameter rebuild functions of `torch._utils`, the
//! storage types (`torch.FloatStorage`, ...), and classes, which become inert [`Value::Object`] records
//! (class name plus the state `BUILD` gives them) so that a whole pickled `nn.Module` can be walked for its
//! parameters. Names in modules that run code (`builtins`, `os`, `subprocess`, `sys`, `posix`, `nt`,
//! `shutil`, `importlib`, `pickle`, `codecs`, `runpy`, `socket`, `ctypes`, `io`, `operator`, `functools`,
//! `types`, `copyreg`, `numpy`, `torch` functions other than the rebuild ones, ...) are refused with an error
//! naming what was asked for, and so is calling (`REDUCE`) anything but the allowed functions.
//!
//! Limits (the file is untrusted): at most [`MAX_OPS`] opcodes, a stack and memo of at most
//! [`MAX_ITEMS`] entries, strings of at most [`MAX_STRING`] bytes; a truncated pickle is an error.

use std::collections::BTreeMap;

/// Most opcodes one pickle may run.
pub const MAX_OPS: usize = 5_000_000;
/// Most entries of the stack, the memo or one container.
pub const MAX_ITEMS: usize = 1_000_000;
/// Longest string or bytes value.
pub const MAX_STRING: usize = 64 << 20;

/// Element types of PyTorch storages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    F64,
    F32,
    F16,
    BF16,
    I64,
    I32,
    I16,
    I8,
    U8,
    Bool,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F64 | DType::I64 => 8,
            DType::F32 | DType::I32 => 4,
            DType::F16 | DType::BF16 | DType::I16 => 2,
            DType::I8 | DType::U8 | DType::Bool => 1,
        }
    }

    fn from_storage(name: &str) -> Option<DType> {
        Some(match name {
            "DoubleStorage" => DType::F64,
            "FloatStorage" => DType::F32,
            "HalfStorage" => DType::F16,
            "BFloat16Storage" => DType::BF16,
            "LongStorage" => DType::I64,
            "IntStorage" => DType::I32,
            "ShortStorage" => DType::I16,
            "CharStorage" => DType::I8,
            "ByteStorage" => DType::U8,
            "BoolStorage" => DType::Bool,
            _ => return None,
        })
    }
}

/// A storage a tensor points into: the file's record `key`, `numel` elements of `dtype`, and, for a
/// legacy-format view, the element offset into its root storage.
#[derive(Debug, Clone, PartialEq)]
pub struct StorageRef {
    pub dtype: DType,
    pub key: String,
    pub numel: usize,
    pub view_offset: usize,
}

/// A tensor: where its elements are, as PyTorch's `_rebuild_tensor_v2` receives them.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorRef {
    pub storage: StorageRef,
    pub offset: usize,
    pub size: Vec<usize>,
    pub stride: Vec<usize>,
}

/// What the reader builds.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    /// An integer wider than 64 bits, as its little-endian two's-complement bytes (the legacy magic).
    Long(Vec<u8>),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    /// Keys in insertion order (an `OrderedDict` is a dict here).
    Dict(Vec<(Value, Value)>),
    /// A name `GLOBAL` gave (module, name); inert.
    Global(String, String),
    /// An instance of a class, never constructed: the class's name, `NEWOBJ`'s arguments and the state
    /// `BUILD` set.
    Object {
        module: String,
        name: String,
        state: Box<Value>,
    },
    Storage(StorageRef),
    Tensor(TensorRef),
}

impl Value {
    /// The entry of a dict or an object's state dict under a string key.
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Dict(items) => items
                .iter()
                .find(|(k, _)| matches!(k, Value::Str(s) if s == key))
                .map(|(_, v)| v),
            Value::Object { state, .. } => state.get(key),
            _ => None,
        }
    }
}

/// Why a pickle was refused.
#[derive(Debug, Clone, PartialEq)]
pub struct PickleError {
    /// Byte offset of the opcode in the pickle.
    pub at: usize,
    pub message: String,
}

impl std::fmt::Display for PickleError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "pickle byte {}: {}", self.at, self.message)
    }
}

type Res<T> = std::result::Result<T, PickleError>;

/// Classes a module pickle may name that become inert records; everything else that is not a rebuild
/// function, a storage type or `OrderedDict` is refused.
fn refused_module(module: &str) -> bool {
    const CODE: [&str; 22] = [
        "builtins",
        "__builtin__",
        "os",
        "posix",
        "nt",
        "sys",
        "subprocess",
        "shutil",
        "importlib",
        "pickle",
        "codecs",
        "runpy",
        "socket",
        "ctypes",
        "io",
        "operator",
        "functools",
        "types",
        "copyreg",
        "copy_reg",
        "numpy",
        "marshal",
    ];
    let root = module.split('.').next().unwrap_or(module);
    CODE.contains(&root)
}

/// Reads one pickle from `data` starting at `start`; returns the value and the offset after STOP.
/// `persistent` turns a persistent id (`BINPERSID`) into a value (PyTorch's storages).
pub fn read(
    data: &[u8],
    start: usize,
    persistent: &dyn Fn(&Value) -> Res<Value>,
) -> Res<(Value, usize)> {
    let mut m = Machine {
        data,
        pos: start,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: BTreeMap::new(),
    };
    let mut ops = 0usize;
    loop {
        ops += 1;
        if ops > MAX_OPS {
            return Err(m.err(format!("more than {MAX_OPS} opcodes")));
        }
        let at = m.pos;
        let op = m.byte()?;
        if let Some(v) = m.step(op, at, persistent)? {
            return Ok((v, m.pos));
        }
        if m.stack.len() > MAX_ITEMS || m.memo.len() > MAX_ITEMS {
            return Err(m.err(format!("more than {MAX_ITEMS} stack or memo entries")));
        }
    }
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: BTreeMap<u64, Value>,
}

impl Machine<'_> {
    fn err(&self, message: impl Into<String>) -> PickleError {
        PickleError {
            at: self.pos,
            message: message.into(),
        }
    }

    fn take(&mut self, n: usize) -> Res<&[u8]> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
            .ok_or_else(|| self.err("truncated pickle"))?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn byte(&mut self) -> Res<u8> {
        Ok(self.take(1)?[0])
    }

    fn uint(&mut self, n: usize) -> Res<u64> {
        let b = self.take(n)?;
        Ok(b.iter()
            .rev()
            .fold(0u64, |acc, &x| (acc << 8) | u64::from(x)))
    }

    fn line(&mut self) -> Res<String> {
        let rest = &self.data[self.pos..];
        let n = rest
            .iter()
            .take(4096)
            .position(|&b| b == b'\n')
            .ok_or_else(|| self.err("truncated pickle (a name without its newline)"))?;
        let s = String::from_utf8_lossy(&rest[..n]).into_owned();
        self.pos += n + 1;
        Ok(s)
    }

    fn string(&mut self, n: u64) -> Res<String> {
        let bytes = self.bytes(n)?;
        String::from_utf8(bytes).map_err(|_| self.err("a string that is not UTF-8"))
    }

    fn bytes(&mut self, n: u64) -> Res<Vec<u8>> {
        let n = usize::try_from(n)
            .ok()
            .filter(|&n| n <= MAX_STRING)
            .ok_or_else(|| self.err(format!("a string of {n} bytes (limit {MAX_STRING})")))?;
        Ok(self.take(n)?.to_vec())
    }

    fn pop(&mut self) -> Res<Value> {
        if self.marks.last().is_some_and(|&m| m >= self.stack.len()) {
            return Err(self.err("the stack is empty above its mark"));
        }
        self.stack
            .pop()
            .ok_or_else(|| self.err("the stack is empty"))
    }

    fn top(&mut self) -> Res<&mut Value> {
        let at = self.pos;
        self.stack.last_mut().ok_or(PickleError {
            at,
            message: "the stack is empty".into(),
        })
    }

    fn pop_mark(&mut self) -> Res<Vec<Value>> {
        let mark = self.marks.pop().ok_or_else(|| self.err("no mark"))?;
        if mark > self.stack.len() {
            return Err(self.err("a mark above the stack"));
        }
        Ok(self.stack.split_off(mark))
    }

    fn push(&mut self, v: Value) {
        self.stack.push(v);
    }

    fn memo_put(&mut self, key: u64) -> Res<()> {
        let v = self
            .stack
            .last()
            .cloned()
            .ok_or_else(|| self.err("PUT on an empty stack"))?;
        self.memo.insert(key, v);
        Ok(())
    }

    fn memo_get(&mut self, key: u64) -> Res<()> {
        let v = self
            .memo
            .get(&key)
            .cloned()
            .ok_or_else(|| self.err(format!("GET of memo {key}, never put")))?;
        self.push(v);
        Ok(())
    }

    fn global(&self, module: String, name: String) -> Res<Value> {
        let allowed = match module.as_str() {
            "collections" => name == "OrderedDict",
            // Containers (a module's `_non_persistent_buffers_set`), built as lists.
            "builtins" | "__builtin__" if matches!(name.as_str(), "set" | "frozenset") => true,
            "torch._utils" => matches!(
                name.as_str(),
                "_rebuild_tensor_v2" | "_rebuild_parameter" | "_rebuild_parameter_with_state"
            ),
            "torch" => DType::from_storage(&name).is_some(),
            m if refused_module(m) => false,
            // A class of the model's own code or of torch.nn: an inert record (never imported).
            m => m != "torch" && name.chars().next().is_some_and(char::is_uppercase),
        };
        if allowed {
            Ok(Value::Global(module, name))
        } else {
            Err(self.err(format!(
                "the pickle asks for {module}.{name}, which a tensor file does not need; refused (nothing was run)"
            )))
        }
    }

    fn reduce(&self, callable: Value, args: Value) -> Res<Value> {
        let Value::Global(module, name) = &callable else {
            return Err(self.err("REDUCE of something that is not a name"));
        };
        let args = match args {
            Value::Tuple(a) => a,
            _ => return Err(self.err("REDUCE arguments that are not a tuple")),
        };
        match (module.as_str(), name.as_str()) {
            ("collections", "OrderedDict") if args.is_empty() => Ok(Value::Dict(Vec::new())),
            ("builtins" | "__builtin__", "set" | "frozenset") => match args.as_slice() {
                [] => Ok(Value::List(Vec::new())),
                [Value::List(items) | Value::Tuple(items)] => Ok(Value::List(items.clone())),
                _ => Err(self.err(format!("{module}.{name} of something that is not a list"))),
            },
            ("torch._utils", "_rebuild_tensor_v2") => self.rebuild_tensor(&args),
            ("torch._utils", "_rebuild_parameter" | "_rebuild_parameter_with_state") => {
                match args.into_iter().next() {
                    Some(t @ Value::Tensor(_)) => Ok(t),
                    _ => Err(self.err("a parameter without its tensor")),
                }
            }
            _ => Err(self.err(format!(
                "the pickle calls {module}.{name}; only tensors, parameters and dicts are rebuilt (refused, nothing was run)"
            ))),
        }
    }

    fn rebuild_tensor(&self, args: &[Value]) -> Res<Value> {
        let Some(Value::Storage(storage)) = args.first() else {
            return Err(self.err("_rebuild_tensor_v2 without a storage"));
        };
        let usize_of = |v: &Value| match v {
            Value::Int(i) if *i >= 0 => Ok(*i as usize),
            _ => Err(self.err("a negative or non-integer tensor offset, size or stride")),
        };
        let dims =
            |v: Option<&Value>| -> Res<Vec<usize>> {
                match v {
                    Some(Value::Tuple(items)) if items.len() <= 16 => {
                        items.iter().map(usize_of).collect()
                    }
                    _ => Err(self
                        .err("a tensor size or stride that is not a tuple of at most 16 integers")),
                }
            };
        let offset = usize_of(args.get(1).unwrap_or(&Value::None))?;
        let size = dims(args.get(2))?;
        let stride = dims(args.get(3))?;
        if size.len() != stride.len() {
            return Err(self.err("a tensor whose size and stride differ in length"));
        }
        // The last element must lie inside the storage.
        let mut last = offset as u128;
        for (&n, &s) in size.iter().zip(&stride) {
            if n == 0 {
                last = 0;
                break;
            }
            last += (n as u128 - 1) * s as u128;
        }
        let empty = size.contains(&0);
        if !empty && last >= storage.numel as u128 {
            return Err(self.err(format!(
                "a tensor of size {size:?} reaches element {last} of a {}-element storage",
                storage.numel
            )));
        }
        Ok(Value::Tensor(TensorRef {
            storage: storage.clone(),
            offset,
            size,
            stride,
        }))
    }

    /// Runs one opcode; `Some(value)` at STOP.
    #[allow(clippy::too_many_lines)] // one match over the format's opcodes
    fn step(
        &mut self,
        op: u8,
        at: usize,
        persistent: &dyn Fn(&Value) -> Res<Value>,
    ) -> Res<Option<Value>> {
        match op {
            0x80 => {
                self.byte()?; // PROTO
            }
            0x95 => {
                self.uint(8)?; // FRAME
            }
            b'.' => return self.pop().map(Some),
            b'(' => self.marks.push(self.stack.len()),
            b'N' => self.push(Value::None),
            0x88 => self.push(Value::Bool(true)),
            0x89 => self.push(Value::Bool(false)),
            b'K' => {
                let v = self.uint(1)? as i64;
                self.push(Value::Int(v));
            }
            b'M' => {
                let v = self.uint(2)? as i64;
                self.push(Value::Int(v));
            }
            b'J' => {
                let v = self.uint(4)? as u32 as i32 as i64;
                self.push(Value::Int(v));
            }
            0x8a => {
                let n = self.byte()? as usize;
                if n > 8 {
                    let b = self.take(n)?.to_vec();
                    self.push(Value::Long(b));
                    return Ok(None);
                }
                let b = self.take(n)?;
                let mut v: i64 = 0;
                for (i, &x) in b.iter().enumerate() {
                    v |= i64::from(x) << (8 * i);
                }
                if n > 0 && n < 8 && b[n - 1] & 0x80 != 0 {
                    v -= 1i64 << (8 * n);
                }
                self.push(Value::Int(v));
            }
            b'G' => {
                let b = self.take(8)?;
                let v = f64::from_be_bytes(b.try_into().expect("8 bytes"));
                self.push(Value::Float(v));
            }
            b'X' => {
                let n = self.uint(4)?;
                let s = self.string(n)?;
                self.push(Value::Str(s));
            }
            0x8c => {
                let n = self.uint(1)?;
                let s = self.string(n)?;
                self.push(Value::Str(s));
            }
            0x8d => {
                let n = self.uint(8)?;
                let s = self.string(n)?;
                self.push(Value::Str(s));
            }
            b'U' => {
                let n = self.uint(1)?;
                let b = self.bytes(n)?;
                self.push(Value::Bytes(b));
            }
            b'T' => {
                let n = self.uint(4)?;
                let b = self.bytes(n)?;
                self.push(Value::Bytes(b));
            }
            b'C' => {
                let n = self.uint(1)?;
                let b = self.bytes(n)?;
                self.push(Value::Bytes(b));
            }
            b'B' => {
                let n = self.uint(4)?;
                let b = self.bytes(n)?;
                self.push(Value::Bytes(b));
            }
            b')' => self.push(Value::Tuple(Vec::new())),
            b']' => self.push(Value::List(Vec::new())),
            b'}' => self.push(Value::Dict(Vec::new())),
            b't' => {
                let items = self.pop_mark()?;
                self.push(Value::Tuple(items));
            }
            b'l' => {
                let items = self.pop_mark()?;
                self.push(Value::List(items));
            }
            b'd' => {
                let items = self.pop_mark()?;
                let dict = pairs(items).map_err(|m| self.err(m))?;
                self.push(Value::Dict(dict));
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                let mut items = Vec::with_capacity(n);
                for _ in 0..n {
                    items.push(self.pop()?);
                }
                items.reverse();
                self.push(Value::Tuple(items));
            }
            b'a' => {
                let v = self.pop()?;
                match self.top()? {
                    Value::List(l) if l.len() < MAX_ITEMS => l.push(v),
                    _ => return Err(self.err("APPEND to something that is not a list")),
                }
            }
            b'e' => {
                let items = self.pop_mark()?;
                match self.top()? {
                    Value::List(l) if l.len() + items.len() <= MAX_ITEMS => l.extend(items),
                    _ => return Err(self.err("APPENDS to something that is not a list")),
                }
            }
            b's' => {
                let v = self.pop()?;
                let k = self.pop()?;
                match self.top()? {
                    Value::Dict(d) if d.len() < MAX_ITEMS => d.push((k, v)),
                    _ => return Err(self.err("SETITEM on something that is not a dict")),
                }
            }
            b'u' => {
                let items = self.pop_mark()?;
                let new = pairs(items).map_err(|m| self.err(m))?;
                match self.top()? {
                    Value::Dict(d) if d.len() + new.len() <= MAX_ITEMS => d.extend(new),
                    _ => return Err(self.err("SETITEMS on something that is not a dict")),
                }
            }
            b'0' => {
                self.pop()?;
            }
            b'2' => {
                let v = self.top()?.clone();
                self.push(v);
            }
            b'1' => {
                self.pop_mark()?;
            }
            b'q' => {
                let k = self.uint(1)?;
                self.memo_put(k)?;
            }
            b'r' => {
                let k = self.uint(4)?;
                self.memo_put(k)?;
            }
            0x94 => {
                let k = self.memo.len() as u64;
                self.memo_put(k)?;
            }
            b'p' => {
                let k = self.line()?;
                let k = k
                    .trim()
                    .parse()
                    .map_err(|_| self.err("PUT without a number"))?;
                self.memo_put(k)?;
            }
            b'h' => {
                let k = self.uint(1)?;
                self.memo_get(k)?;
            }
            b'j' => {
                let k = self.uint(4)?;
                self.memo_get(k)?;
            }
            b'g' => {
                let k = self.line()?;
                let k = k
                    .trim()
                    .parse()
                    .map_err(|_| self.err("GET without a number"))?;
                self.memo_get(k)?;
            }
            b'c' => {
                let module = self.line()?;
                let name = self.line()?;
                let g = self.global(module, name)?;
                self.push(g);
            }
            0x93 => {
                let name = self.pop()?;
                let module = self.pop()?;
                let (Value::Str(module), Value::Str(name)) = (module, name) else {
                    return Err(self.err("STACK_GLOBAL of something that is not two strings"));
                };
                let g = self.global(module, name)?;
                self.push(g);
            }
            b'R' => {
                let args = self.pop()?;
                let callable = self.pop()?;
                let v = self.reduce(callable, args)?;
                self.push(v);
            }
            0x81 => {
                let _args = self.pop()?;
                let class = self.pop()?;
                let Value::Global(module, name) = class else {
                    return Err(self.err("NEWOBJ of something that is not a class name"));
                };
                self.push(Value::Object {
                    module,
                    name,
                    state: Box::new(Value::None),
                });
            }
            b'b' => {
                let state = self.pop()?;
                match self.top()? {
                    Value::Object { state: s, .. } => **s = state,
                    // OrderedDict subclasses and dicts carry no state a tensor file needs.
                    Value::Dict(_) => {}
                    _ => return Err(self.err("BUILD of something that is not an object")),
                }
            }
            b'Q' => {
                let pid = self.pop()?;
                let v = persistent(&pid).map_err(|e| PickleError { at, ..e })?;
                self.push(v);
            }
            other => {
                return Err(PickleError {
                    at,
                    message: format!("opcode 0x{other:02x} is not one a tensor file uses; refused"),
                })
            }
        }
        Ok(None)
    }
}

fn pairs(items: Vec<Value>) -> std::result::Result<Vec<(Value, Value)>, String> {
    if !items.len().is_multiple_of(2) {
        return Err("a dict with an odd number of items".into());
    }
    let mut out = Vec::with_capacity(items.len() / 2);
    let mut it = items.into_iter();
    while let (Some(k), Some(v)) = (it.next(), it.next()) {
        out.push((k, v));
    }
    Ok(out)
}

/// PyTorch's persistent ids: a storage, `('storage', storage_type, key, location, numel[, view])`, the
/// view (legacy format) being `None` or `(view_key, offset, size)`; or, in a legacy whole-module file, a
/// module class, `('module', class, source_file, source)`, which stands for the class's name (the
/// source text is ignored, never run).
pub fn storage_from_pid(pid: &Value) -> std::result::Result<Value, PickleError> {
    let err = |m: &str| PickleError {
        at: 0,
        message: m.to_string(),
    };
    let Value::Tuple(items) = pid else {
        return Err(err("a persistent id that is not a tuple"));
    };
    match items.first() {
        Some(Value::Str(s)) if s == "storage" => {}
        Some(Value::Str(s)) if s == "module" => {
            return match items.get(1) {
                Some(g @ Value::Global(..)) => Ok(g.clone()),
                _ => Err(err("a module persistent id without its class name")),
            }
        }
        _ => {
            return Err(err(
                "a persistent id that is neither a storage nor a module class",
            ))
        }
    }
    let dtype = match items.get(1) {
        Some(Value::Global(m, n)) if m == "torch" => DType::from_storage(n),
        _ => None,
    }
    .ok_or_else(|| err("a storage of an unknown type"))?;
    let key = match items.get(2) {
        Some(Value::Str(s)) => s.clone(),
        Some(Value::Int(i)) => i.to_string(),
        _ => return Err(err("a storage without a key")),
    };
    let numel = match items.get(4) {
        Some(Value::Int(n)) if *n >= 0 => *n as usize,
        _ => return Err(err("a storage without its element count")),
    };
    let (key, numel, view_offset) = match items.get(5) {
        None | Some(Value::None) => (key, numel, 0),
        Some(Value::Tuple(v)) => match v.as_slice() {
            [_, Value::Int(offset), Value::Int(size)] if *offset >= 0 && *size >= 0 => {
                (key, *size as usize, *offset as usize)
            }
            _ => return Err(err("a storage view that is not (key, offset, size)")),
        },
        _ => return Err(err("a storage view that is not a tuple")),
    };
    Ok(Value::Storage(StorageRef {
        dtype,
        key,
        numel,
        view_offset,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_pid(_: &Value) -> Res<Value> {
        Err(PickleError {
            at: 0,
            message: "no persistent ids here".into(),
        })
    }

    #[test]
    fn reads_containers_and_numbers() {
        // Protocol 2: {"a": (1, -2, 3.5), "b": [True, None]}: hand-assembled opcodes.
        let mut p = vec![0x80, 2, b'}', b'q', 0, b'('];
        p.extend([0x8c, 1, b'a']);
        p.extend([b'K', 1, b'J', 0xfe, 0xff, 0xff, 0xff, b'G']);
        p.extend(3.5f64.to_be_bytes());
        p.push(0x87);
        p.extend([0x8c, 1, b'b', b']', b'(', 0x88, b'N', b'e', b'u', b'.']);
        let (v, end) = read(&p, 0, &no_pid).unwrap();
        assert_eq!(end, p.len());
        assert_eq!(
            v.get("a"),
            Some(&Value::Tuple(vec![
                Value::Int(1),
                Value::Int(-2),
                Value::Float(3.5)
            ]))
        );
        assert_eq!(
            v.get("b"),
            Some(&Value::List(vec![Value::Bool(true), Value::None]))
        );
    }

    #[test]
    fn refuses_code_and_names_what_was_asked_for() {
        // cos\nsystem\n(S'echo hi'\ntR. : the classic os.system pickle.
        let p = b"cos\nsystem\n(X\x07\x00\x00\x00echo hitR.";
        let e = read(p, 0, &no_pid).unwrap_err();
        assert!(e.message.contains("os.system"), "{e}");
        let p = b"cbuiltins\neval\n.";
        let e = read(p, 0, &no_pid).unwrap_err();
        assert!(e.message.contains("builtins.eval"), "{e}");
        // A class may be named (an inert record) but not called.
        let p = b"cmymodel\nNet\n)R.";
        let e = read(p, 0, &no_pid).unwrap_err();
        assert!(e.message.contains("calls mymodel.Net"), "{e}");
        // A set is a container (a module's `_non_persistent_buffers_set`): built as a list, but a
        // builtin beside it is still refused.
        let p = b"c__builtin__\nset\n(]K\x01atR.";
        assert_eq!(
            read(p, 0, &no_pid).unwrap().0,
            Value::List(vec![Value::Int(1)])
        );
        let p = b"c__builtin__\ngetattr\n.";
        let e = read(p, 0, &no_pid).unwrap_err();
        assert!(e.message.contains("__builtin__.getattr"), "{e}");
    }

    #[test]
    fn truncated_and_unknown_opcodes_are_errors() {
        assert!(read(b"\x80\x02}q", 0, &no_pid).is_err());
        assert!(read(b"X\xff\xff\xff\x7f", 0, &no_pid).is_err());
        let e = read(b"i__main__\nX\n.", 0, &no_pid).unwrap_err();
        assert!(e.message.contains("opcode 0x69"), "{e}");
    }
}
